// Pinocchio's RNEA and ABA behind a plain C interface, for the compiled simulation step.
//
// The model is rebuilt from numbers Python reads off its pin.Model (joint types, axes,
// parents, placements, inertias, armature, gravity), in a joint collection restricted to the
// one-degree-of-freedom joints (revolute and prismatic, aligned or not). That keeps the
// template instantiations, and the build, small; a model with any other joint is not offered
// to this library (puma_fuzzy/model/native.py checks). No dynamics are written here: the two
// calls are pinocchio::rnea and pinocchio::aba.
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/aba.hpp>

#include <memory>
#include <new>
#include <string>

namespace pinocchio
{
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
    // the model's bookkeeping asks for a mimic type; no model offered here has one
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
  typedef pin::ModelTpl<double, 0, pin::JointCollectionOneDofTpl> Model;
  typedef pin::DataTpl<double, 0, pin::JointCollectionOneDofTpl> Data;
  typedef pin::JointModelTpl<double, 0, pin::JointCollectionOneDofTpl> JointModel;

  // RNEA and ABA overwrite every Data field they read, so the models of one arm (the rows of
  // a batch, each with its own inertias) can share one Data: one scratch in cache, not B.
  struct Handle
  {
    Model model;
    std::shared_ptr<Data> data;
    explicit Handle(const Model & m)
    : model(m)
    , data(std::make_shared<Data>(m))
    {
    }
  };

  JointModel joint_of(int type, const double * axis)
  {
    const Eigen::Vector3d ax(axis[0], axis[1], axis[2]);
    switch (type)
    {
    case 0:
      return JointModel(pin::JointModelRevoluteTpl<double, 0, 0>());
    case 1:
      return JointModel(pin::JointModelRevoluteTpl<double, 0, 1>());
    case 2:
      return JointModel(pin::JointModelRevoluteTpl<double, 0, 2>());
    case 3:
      return JointModel(pin::JointModelRevoluteUnalignedTpl<double, 0>(ax));
    case 4:
      return JointModel(pin::JointModelPrismaticTpl<double, 0, 0>());
    case 5:
      return JointModel(pin::JointModelPrismaticTpl<double, 0, 1>());
    case 6:
      return JointModel(pin::JointModelPrismaticTpl<double, 0, 2>());
    default:
      return JointModel(pin::JointModelPrismaticUnalignedTpl<double, 0>(ax));
    }
  }
} // namespace

extern "C" {

// Joint j = 1..n_joints: type (0 RX, 1 RY, 2 RZ, 3 revolute about axis, 4 PX, 5 PY, 6 PZ,
// 7 prismatic along axis), axis[3 j], parent (0 = universe), placement[12 j] (rotation row by
// row, then translation), inertia[13 j] (mass, lever, rotational inertia about the centre of
// mass row by row); armature[n_joints]; gravity[6] (linear, angular). Returns the handle, or
// null when the numbers do not make a model.
void * pfs_new(
  int n_joints,
  const int * types,
  const int * parents,
  const double * axes,
  const double * placements,
  const double * inertias,
  const double * armature,
  const double * gravity)
{
  try
  {
    Model model;
    for (int j = 0; j < n_joints; ++j)
    {
      const double * P = placements + 12 * j;
      Eigen::Matrix3d R;
      R << P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8];
      const pin::SE3 M(R, Eigen::Vector3d(P[9], P[10], P[11]));
      const pin::JointIndex id =
        model.addJoint(parents[j], joint_of(types[j], axes + 3 * j), M, "j" + std::to_string(j));
      const double * I = inertias + 13 * j;
      Eigen::Matrix3d Ic;
      Ic << I[4], I[5], I[6], I[7], I[8], I[9], I[10], I[11], I[12];
      model.inertias[id] =
        pin::Inertia(I[0], Eigen::Vector3d(I[1], I[2], I[3]), pin::Symmetric3(Ic));
    }
    for (int j = 0; j < model.nv; ++j)
      model.armature[j] = armature[j];
    model.gravity = pin::Motion(
      Eigen::Vector3d(gravity[0], gravity[1], gravity[2]),
      Eigen::Vector3d(gravity[3], gravity[4], gravity[5]));
    return new (std::nothrow) Handle(model);
  }
  catch (...)
  {
    return nullptr;
  }
}

void pfs_free(void * h)
{
  delete static_cast<Handle *>(h);
}

int pfs_nv(void * h)
{
  return static_cast<Handle *>(h)->model.nv;
}

// Let h use the Data of `from` (same joints, same parents: checked here; returns 0 if not).
int pfs_share_data(void * h, void * from)
{
  Handle & a = *static_cast<Handle *>(h);
  const Handle & b = *static_cast<Handle *>(from);
  if (a.model.njoints != b.model.njoints || a.model.nv != b.model.nv || a.model.parents != b.model.parents)
    return 0;
  for (int j = 1; j < a.model.njoints; ++j)
    if (a.model.joints[(std::size_t)j].shortname() != b.model.joints[(std::size_t)j].shortname())
      return 0;
  a.data = b.data;
  return 1;
}

// out = rnea(q, v, a) = M(q) a + C(q, v) v + G(q) (+ armature a), N m.
void pfs_rnea(void * hp, const double * q, const double * v, const double * a, double * out)
{
  Handle & h = *static_cast<Handle *>(hp);
  const int n = h.model.nv;
  Data & data = *h.data;
  pin::rnea(
    h.model, data, Eigen::Map<const Eigen::VectorXd>(q, n),
    Eigen::Map<const Eigen::VectorXd>(v, n), Eigen::Map<const Eigen::VectorXd>(a, n));
  Eigen::Map<Eigen::VectorXd>(out, n) = data.tau;
}

// out = aba(q, v, tau) = M(q)^-1 (tau - C(q, v) v - G(q)), rad/s^2; world != 0: WORLD convention.
void pfs_aba(
  void * hp, const double * q, const double * v, const double * tau, double * out, int world)
{
  Handle & h = *static_cast<Handle *>(hp);
  const int n = h.model.nv;
  Data & data = *h.data;
  pin::aba(
    h.model, data, Eigen::Map<const Eigen::VectorXd>(q, n),
    Eigen::Map<const Eigen::VectorXd>(v, n), Eigen::Map<const Eigen::VectorXd>(tau, n),
    world ? pin::Convention::WORLD : pin::Convention::LOCAL);
  Eigen::Map<Eigen::VectorXd>(out, n) = data.ddq;
}

} // extern "C"
