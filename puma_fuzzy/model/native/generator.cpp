// The dynamics generator: Pinocchio's RNEA and ABA of one robot structure, run on casadi::SX
// symbols, written out as plain C by casadi's code generator.
//
// usage: pf_codegen STRUCTURE_FILE OUT_C
//
// STRUCTURE_FILE (text): n_joints, then one line per joint j = 1..n_joints:
//   type parent ax ay az R00 R01 R02 R10 R11 R12 R20 R21 R22 tx ty tz
// type: 0 RX, 1 RY, 2 RZ, 3 revolute about (ax, ay, az), 4 PX, 5 PY, 6 PZ, 7 prismatic along
// (ax, ay, az); parent: 0 = the universe; R, t: the joint's placement in its parent.
//
// The structure (joints, axes, parents, placements) is fixed in the code; the inertial
// parameters are inputs, so every plant of one structure shares the generated functions:
//   p = [m, cx, cy, cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz] per joint (mass, centre of mass and the
//       rotational inertia about it, in the joint frame), then armature[nv], gravity[3].
// Written here: the model built from those numbers; no dynamics: the two calls are
// pinocchio::rnea and pinocchio::aba (LOCAL convention).
//
// The C file ends with the C interface the compiled step calls:
//   void pfg_rnea(const double *p, const double *q, const double *v, const double *a, double *tau)
//   void pfg_aba(const double *p, const double *q, const double *v, const double *tau,
//                double *ddq, int world)          (world is ignored: one convention)
//   int pfg_nv(void), int pfg_n_params(void), const char *pfg_structure(void)
#include <pinocchio/autodiff/casadi.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/aba.hpp>

#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

namespace pinocchio
{
  // the one-degree-of-freedom joints only: a small set of template instantiations
  template<typename _Scalar, int _Options>
  struct JointCollectionOneDofTpl
  {
    typedef _Scalar Scalar;
    static constexpr int Options = _Options;
    typedef JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
    typedef JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
    typedef JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
    typedef JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
    typedef JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
    typedef JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
    typedef JointModelPrismaticTpl<Scalar, Options, 2> JointModelPZ;
    typedef JointModelPrismaticUnalignedTpl<Scalar, Options> JointModelPrismaticUnaligned;
    // the model's bookkeeping asks for a mimic type; no structure given here has one
    typedef JointModelMimicTpl<Scalar, Options, ::pinocchio::JointCollectionOneDofTpl>
      JointModelMimic;
    typedef boost::variant<
      JointModelRX, JointModelRY, JointModelRZ, JointModelRevoluteUnaligned, JointModelPX,
      JointModelPY, JointModelPZ, JointModelPrismaticUnaligned,
      boost::recursive_wrapper<JointModelMimic>>
      JointModelVariant;

    typedef JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
    typedef JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
    typedef JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
    typedef JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
    typedef JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
    typedef JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
    typedef JointDataPrismaticTpl<Scalar, Options, 2> JointDataPZ;
    typedef JointDataPrismaticUnalignedTpl<Scalar, Options> JointDataPrismaticUnaligned;
    typedef JointDataMimicTpl<Scalar, Options, ::pinocchio::JointCollectionOneDofTpl>
      JointDataMimic;
    typedef boost::variant<
      JointDataRX, JointDataRY, JointDataRZ, JointDataRevoluteUnaligned, JointDataPX,
      JointDataPY, JointDataPZ, JointDataPrismaticUnaligned,
      boost::recursive_wrapper<JointDataMimic>>
      JointDataVariant;
  };
} // namespace pinocchio

namespace
{
  namespace pin = pinocchio;
  typedef casadi::SX SX;
  typedef pin::ModelTpl<SX, 0, pin::JointCollectionOneDofTpl> Model;
  typedef pin::DataTpl<SX, 0, pin::JointCollectionOneDofTpl> Data;
  typedef pin::JointModelTpl<SX, 0, pin::JointCollectionOneDofTpl> JointModel;
  typedef Eigen::Matrix<SX, 3, 1> Vec3;
  typedef Eigen::Matrix<SX, 3, 3> Mat3;
  typedef Eigen::Matrix<SX, Eigen::Dynamic, 1> VecX;

  Vec3 vec3(const SX & x, const SX & y, const SX & z)
  {
    Vec3 out;
    out << x, y, z;
    return out;
  }

  JointModel joint_of(int type, const double * a)
  {
    const Vec3 ax = vec3(SX(a[0]), SX(a[1]), SX(a[2]));
    switch (type)
    {
    case 0:
      return JointModel(pin::JointModelRevoluteTpl<SX, 0, 0>());
    case 1:
      return JointModel(pin::JointModelRevoluteTpl<SX, 0, 1>());
    case 2:
      return JointModel(pin::JointModelRevoluteTpl<SX, 0, 2>());
    case 3:
      return JointModel(pin::JointModelRevoluteUnalignedTpl<SX, 0>(ax));
    case 4:
      return JointModel(pin::JointModelPrismaticTpl<SX, 0, 0>());
    case 5:
      return JointModel(pin::JointModelPrismaticTpl<SX, 0, 1>());
    case 6:
      return JointModel(pin::JointModelPrismaticTpl<SX, 0, 2>());
    default:
      return JointModel(pin::JointModelPrismaticUnalignedTpl<SX, 0>(ax));
    }
  }

  VecX as_vec(const SX & s)
  {
    VecX out(s.size1());
    for (casadi_int i = 0; i < s.size1(); ++i)
      out[i] = s(i);
    return out;
  }

  SX as_sx(const VecX & v)
  {
    SX out = SX::zeros(v.size(), 1);
    for (Eigen::Index i = 0; i < v.size(); ++i)
      out(i) = v[i];
    return out;
  }

  // the C interface: fixed-size argument and work arrays on the stack
  void wrapper(std::ostream & out, const casadi::Function & f, const char * name, bool aba)
  {
    out << "void pfg_" << name << "(const double *p, const double *q, const double *v, "
        << "const double *x, double *out" << (aba ? ", int world" : "") << ")\n{\n"
        << "  const casadi_real *arg[" << std::max<casadi_int>(f.sz_arg(), 4) << "];\n"
        << "  casadi_real *res[" << std::max<casadi_int>(f.sz_res(), 1) << "];\n"
        << "  casadi_int iw[" << f.sz_iw() + 1 << "];\n"
        << "  casadi_real w[" << f.sz_w() + 1 << "];\n"
        << (aba ? "  (void)world;\n" : "")
        << "  arg[0] = q; arg[1] = v; arg[2] = x; arg[3] = p; res[0] = out;\n"
        << "  " << f.name() << "(arg, res, iw, w, 0);\n}\n";
  }
} // namespace

int main(int argc, char ** argv)
{
  if (argc != 3)
  {
    std::cerr << "usage: pf_codegen STRUCTURE_FILE OUT_C\n";
    return 2;
  }
  std::ifstream in(argv[1]);
  std::stringstream text;
  text << in.rdbuf();
  std::istringstream fields(text.str());
  int nj = 0;
  fields >> nj;
  if (!fields || nj < 1 || nj > 200)
  {
    std::cerr << "pf_codegen: " << argv[1] << ": expected a joint count 1..200 first\n";
    return 2;
  }
  const int np = 11 * nj + 3;
  const SX p = SX::sym("p", np);
  Model model;
  for (int j = 0; j < nj; ++j)
  {
    int type = -1, parent = -1;
    double a[3], P[12];
    fields >> type >> parent >> a[0] >> a[1] >> a[2];
    for (double & x : P)
      fields >> x;
    if (!fields || type < 0 || type > 7 || parent < 0 || parent > j)
    {
      std::cerr << "pf_codegen: joint line " << j + 1 << " is not 'type parent axis[3] R[9] t[3]'"
                << " with type 0..7 and a parent among the earlier joints\n";
      return 2;
    }
    Mat3 R;
    R << SX(P[0]), SX(P[1]), SX(P[2]), SX(P[3]), SX(P[4]), SX(P[5]), SX(P[6]), SX(P[7]),
      SX(P[8]);
    const pin::SE3Tpl<SX, 0> M(R, vec3(SX(P[9]), SX(P[10]), SX(P[11])));
    const pin::JointIndex id =
      model.addJoint(parent, joint_of(type, a), M, "j" + std::to_string(j + 1));
    const int o = 10 * j;
    model.inertias[id] = pin::InertiaTpl<SX, 0>(
      p(o), vec3(p(o + 1), p(o + 2), p(o + 3)),
      pin::Symmetric3Tpl<SX, 0>(p(o + 4), p(o + 5), p(o + 6), p(o + 7), p(o + 8), p(o + 9)));
  }
  for (int j = 0; j < model.nv; ++j)
    model.armature[j] = p(10 * nj + j);
  model.gravity.linear(vec3(p(11 * nj), p(11 * nj + 1), p(11 * nj + 2)));
  model.gravity.angular(vec3(SX(0), SX(0), SX(0)));

  Data data(model);
  const int n = model.nv;
  const SX q = SX::sym("q", n), v = SX::sym("v", n), x = SX::sym("x", n);
  pin::rnea(model, data, as_vec(q), as_vec(v), as_vec(x));
  const casadi::Function rnea("pfg_rnea_sx", {q, v, x, p}, {as_sx(data.tau)});
  pin::aba(model, data, as_vec(q), as_vec(v), as_vec(x), pin::Convention::LOCAL);
  const casadi::Function aba("pfg_aba_sx", {q, v, x, p}, {as_sx(data.ddq)});

  casadi::CodeGenerator gen("pfg", {{"with_header", false}, {"casadi_int", "long long int"}});
  gen.add(rnea);
  gen.add(aba);
  std::ofstream out(argv[2]);
  out << gen.dump();
  out << "\n/* puma_fuzzy: the compiled step's C interface */\n";
  wrapper(out, rnea, "rnea", false);
  wrapper(out, aba, "aba", true);
  out << "int pfg_nv(void) { return " << n << "; }\n"
      << "int pfg_n_params(void) { return " << np << "; }\n";
  std::cerr << "rnea " << rnea.n_instructions() << " instructions, aba " << aba.n_instructions()
            << "\n";
  out.close();
  return out ? 0 : 1;
}
