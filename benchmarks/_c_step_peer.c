/* Benchmark peer: the fixed-gain CTC step in plain C, with the SAME generated dynamics.
 *
 * usage: c_step LIBRARY INPUT_FILE B N LOG
 * LIBRARY: the robot structure's generated dynamics (puma_fuzzy.model.native);
 * INPUT_FILE (float64, written by bench_simulation.py): n, np; the controller's parameter
 * row (np), its Fv (n), Fc (n); per plant: its parameter row (np), Fv (n), Fc (n); Kp (n), Kv (n), dt;
 * q_d, v_d, a_d on the grid (N + 1 rows of n each); q0 (B rows of n).
 * Per step and plant: e = q_d - q, a_cmd = a_d + Kv e' + Kp e,
 * tau = RNEA(p_ctrl; q, v, a_cmd) + Fv v + Fc sign(v)  (the controller's model, friction
 * compensated), ddq = ABA(p_b; q, v, tau - Fv_b v - Fc_b sign(v)), the log row (LOG = 1:
 * q, v, ddq, tau of every step), then v += dt ddq, q += dt v (semi-implicit Euler).
 * LOG = 2, the step as the toolkit's kernel takes it: also the torque clipped to its limit
 * (none: +-inf, as the benchmark's fixed-gain controller), Kp and Kv logged, and the
 * divergence test (every |q|, |v| of the new state below 1e4 and finite; stop if not).
 * Prints: seconds of the loop and a checksum.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef void (*rnea_t)(const double *, const double *, const double *, const double *, double *);
typedef void (*aba_t)(const double *, const double *, const double *, const double *, double *,
                      int);

static double sgn(double x) { return (x > 0) - (x < 0); }

int main(int argc, char **argv)
{
  if (argc != 6) { fprintf(stderr, "usage: c_step LIBRARY INPUT B N LOG\n"); return 2; }
  void *lib = dlopen(argv[1], RTLD_NOW);
  if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
  rnea_t rnea = (rnea_t)dlsym(lib, "pfg_rnea");
  aba_t aba = (aba_t)dlsym(lib, "pfg_aba");
  const int B = atoi(argv[3]), N = atoi(argv[4]), LOG = atoi(argv[5]);
  FILE *f = fopen(argv[2], "rb");
  double hdr[2];
  if (!f || fread(hdr, 8, 2, f) != 2) return 2;
  const int n = (int)hdr[0], np = (int)hdr[1];
  double *pc = malloc(8 * np), *cFv = malloc(8 * n), *cFc = malloc(8 * n), *P = malloc(8 * (size_t)B * np), *Fv = malloc(8 * B * n),
         *Fc = malloc(8 * B * n), *Kp = malloc(8 * n), *Kv = malloc(8 * n), dt;
  double *Qd = malloc(8 * (size_t)(N + 1) * n), *Vd = malloc(8 * (size_t)(N + 1) * n),
         *Ad = malloc(8 * (size_t)(N + 1) * n), *q = malloc(8 * B * n), *v = calloc(B * n, 8);
  size_t ok = fread(pc, 8, np, f) + fread(cFv, 8, n, f) + fread(cFc, 8, n, f);
  for (int b = 0; b < B; ++b)
  {
    ok += fread(P + (size_t)b * np, 8, np, f);
    ok += fread(Fv + b * n, 8, n, f);
    ok += fread(Fc + b * n, 8, n, f);
  }
  ok += fread(Kp, 8, n, f) + fread(Kv, 8, n, f) + fread(&dt, 8, 1, f);
  ok += fread(Qd, 8, (size_t)(N + 1) * n, f) + fread(Vd, 8, (size_t)(N + 1) * n, f);
  ok += fread(Ad, 8, (size_t)(N + 1) * n, f) + fread(q, 8, (size_t)B * n, f);
  fclose(f);
  (void)ok;
  double *logq = NULL, *logv = NULL, *loga = NULL, *logt = NULL, *logkp = NULL, *logkv = NULL;
  if (LOG)
  {
    size_t sz = 8 * (size_t)(N + 1) * B * n;
    logq = malloc(sz); logv = malloc(sz); loga = malloc(sz); logt = malloc(sz);
    if (LOG == 2) { logkp = malloc(sz); logkv = malloc(sz); }
  }
  double lim[64];
  for (int j = 0; j < n; ++j) lim[j] = INFINITY;
  const double limit = 1e4;
  double a_cmd[64], tau[64], x[64], ddq[64];
  struct timespec t0, t1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (int k = 0; k <= N; ++k)
  {
    const double *qd = Qd + k * n, *vd = Vd + k * n, *ad = Ad + k * n;
    for (int b = 0; b < B; ++b)
    {
      double *qb = q + b * n, *vb = v + b * n;
      for (int j = 0; j < n; ++j)
        a_cmd[j] = ad[j] + Kv[j] * (vd[j] - vb[j]) + Kp[j] * (qd[j] - qb[j]);
      rnea(pc, qb, vb, a_cmd, tau);
      for (int j = 0; j < n; ++j)
      {
        tau[j] += cFv[j] * vb[j] + cFc[j] * sgn(vb[j]);  /* the controller's friction */
        if (LOG == 2) tau[j] = tau[j] < -lim[j] ? -lim[j] : (tau[j] > lim[j] ? lim[j] : tau[j]);
        x[j] = tau[j] - Fv[b * n + j] * vb[j] - Fc[b * n + j] * sgn(vb[j]);
      }
      aba(P + (size_t)b * np, qb, vb, x, ddq, 0);
      if (LOG)
      {
        size_t o = ((size_t)k * B + b) * n;
        for (int j = 0; j < n; ++j)
        {
          logq[o + j] = qb[j]; logv[o + j] = vb[j]; loga[o + j] = ddq[j]; logt[o + j] = tau[j];
          if (LOG == 2) { logkp[o + j] = Kp[j]; logkv[o + j] = Kv[j]; }
        }
      }
      if (k < N)
      {
        int ok = 1;
        for (int j = 0; j < n; ++j)
        {
          vb[j] += dt * ddq[j];
          qb[j] += dt * vb[j];
          if (LOG == 2) ok &= fabs(qb[j]) < limit && fabs(vb[j]) < limit;
        }
        if (!ok) { fprintf(stderr, "diverged at step %d\n", k); return 1; }
      }
    }
  }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  double sum = 0;
  for (int i = 0; i < B * n; ++i) sum += q[i];
  printf("%.9f %.17g\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec), sum);
  return 0;
}
