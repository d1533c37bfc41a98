// One learning trial of the predefined-time PD-type ILC, over Pinocchio's C++ API.
//
// The same algorithm as pdtilc_pin/simulate.py (the reference implementation), with
// the whole RK4 loop in C++ so that a stage costs about what crba + nonLinearEffects
// cost. At each stage, with e = q − q_d and w = S0·exp(−α·t):
//   S  = ė + φ(e) − w
//   u0 = u_k(t) + H1·S + H2·(−q̈_d + φ'(e)·ė + α·w)
//   (M(q) − H2)·q̈ = u0 + d − h(q, q̇),   u = u0 + H2·q̈
// Exposed with a plain C ABI and called through ctypes (no Python headers needed).

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/LU>

#include "surface.hpp"

#include <cmath>
#include <string>

namespace {

using pinocchio::Model;
using pinocchio::Data;
using pinocchio::SE3;
using pinocchio::Inertia;
using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Joint type codes shared with kernel.py.
enum JointCode { RX = 0, RY = 1, RZ = 2, RU = 3, PX = 4, PY = 5, PZ = 6, PU = 7 };

bool build_model(Model& model, int njoints, const int* parents, const int* types, const double* axes,
                 const double* placements, const double* inertias, const double* gravity) {
  for (int i = 1; i < njoints; ++i) {
    const double* pl = placements + 12 * i;
    Eigen::Matrix3d R;
    R << pl[0], pl[1], pl[2], pl[3], pl[4], pl[5], pl[6], pl[7], pl[8];
    const SE3 placement(R, Eigen::Vector3d(pl[9], pl[10], pl[11]));
    const Eigen::Vector3d axis(axes[3 * i], axes[3 * i + 1], axes[3 * i + 2]);
    const std::string name = "j" + std::to_string(i);
    const auto parent = static_cast<pinocchio::JointIndex>(parents[i]);
    pinocchio::JointIndex id;
    switch (types[i]) {
      case RX: id = model.addJoint(parent, pinocchio::JointModelRX(), placement, name); break;
      case RY: id = model.addJoint(parent, pinocchio::JointModelRY(), placement, name); break;
      case RZ: id = model.addJoint(parent, pinocchio::JointModelRZ(), placement, name); break;
      case RU: id = model.addJoint(parent, pinocchio::JointModelRevoluteUnaligned(axis), placement, name); break;
      case PX: id = model.addJoint(parent, pinocchio::JointModelPX(), placement, name); break;
      case PY: id = model.addJoint(parent, pinocchio::JointModelPY(), placement, name); break;
      case PZ: id = model.addJoint(parent, pinocchio::JointModelPZ(), placement, name); break;
      case PU: id = model.addJoint(parent, pinocchio::JointModelPrismaticUnaligned(axis), placement, name); break;
      default: return false;
    }
    const double* in = inertias + 10 * i;
    Eigen::Matrix3d I;
    I << in[4], in[5], in[7], in[5], in[6], in[8], in[7], in[8], in[9];
    // Set, not append: the inertia is copied bit for bit from the Python model.
    model.inertias[id] = Inertia(in[0], Eigen::Vector3d(in[1], in[2], in[3]), I);
  }
  model.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
  return true;
}

using Surface = pdtilc::Surface;

}  // namespace

extern "C" {

// Returns 0 on success, 1 when the state diverged (time in *fail_time), 2 when M − H2
// is singular, 3 for an unknown joint type.
int pdtilc_run_trial(int njoints, const int* parents, const int* types, const double* axes,
                     const double* placements, const double* inertias, const double* gravity,
                     int n, int steps, double dt,
                     const double* qd, const double* vd, const double* ad, const double* decay,
                     const double* u_half, const double* d_half, double* s0_out,
                     const double* H1_in, const double* H2_in,
                     double c, double a, double b, double lam, double alpha, double eps,
                     const double* x0, double bound,
                     double* q_out, double* v_out, double* qdd_out, double* u_out, double* e_out,
                     double* ed_out, double* s_out, double* sd_out, double* M_out, double* fail_time) {
  Model model;
  if (!build_model(model, njoints, parents, types, axes, placements, inertias, gravity)) return 3;
  Data data(model);
  const Surface sf{c, a, b, lam, alpha, std::pow(eps, lam)};
  const Eigen::Map<const RowMat> H1(H1_in, n, n), H2(H2_in, n, n);
  // S0 = ė(0) + φ(e(0)), computed here with the stage's own arithmetic so that S(0) = 0 exactly.
  Vec s0(n);
  for (int i = 0; i < n; ++i) {
    double phi0, dphi0;
    sf.phi(x0[i] - qd[i], phi0, dphi0);
    s0[i] = (x0[n + i] - vd[i]) + phi0;
    s0_out[i] = s0[i];
  }

  Vec e(n), ed(n), s(n), rest(n), u0(n), rhs(n), qdd(n), u(n), qs(n), vs(n);
  Mat A(n, n);
  Eigen::PartialPivLU<Mat> lu(n);

  // One stage at half-grid index j: returns q̈ in qdd and fills e, ed, s, rest, u.
  auto stage = [&](const Vec& q, const Vec& v, int j) -> bool {
    const double* qdj = qd + j * n;
    const double* vdj = vd + j * n;
    const double* adj = ad + j * n;
    const double w_scale = decay[j];
    for (int i = 0; i < n; ++i) {
      e[i] = q[i] - qdj[i];
      ed[i] = v[i] - vdj[i];
      double phi, dphi;
      sf.phi(e[i], phi, dphi);
      const double w = s0[i] * w_scale;
      s[i] = ed[i] + phi - w;
      rest[i] = -adj[i] + dphi * ed[i] + sf.alpha * w;
    }
    u0.noalias() = H1 * s;
    u0.noalias() += H2 * rest;
    for (int i = 0; i < n; ++i) u0[i] += u_half[j * n + i];
    pinocchio::crba(model, data, q);
    data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose();
    pinocchio::nonLinearEffects(model, data, q, v);
    A = data.M - H2;
    for (int i = 0; i < n; ++i) rhs[i] = u0[i] + d_half[j * n + i] - data.nle[i];
    lu.compute(A);
    if (!(std::abs(lu.determinant()) > 0.0)) return false;
    qdd = lu.solve(rhs);
    return true;
  };

  Vec q = Eigen::Map<const Vec>(x0, n), v = Eigen::Map<const Vec>(x0 + n, n);
  Vec a1(n), a2(n), a3(n), a4(n), v2(n), v3(n), v4(n);
  for (int k = 0; k <= steps; ++k) {
    const int j = 2 * k;
    if (!stage(q, v, j)) { *fail_time = k * dt; return 2; }
    a1 = qdd;
    u.noalias() = H2 * a1;
    u += u0;
    for (int i = 0; i < n; ++i) {
      const int o = k * n + i;
      q_out[o] = q[i]; v_out[o] = v[i]; qdd_out[o] = a1[i]; u_out[o] = u[i];
      e_out[o] = e[i]; ed_out[o] = ed[i]; s_out[o] = s[i]; sd_out[o] = rest[i] + a1[i];
    }
    Eigen::Map<Mat>(M_out + static_cast<long>(k) * n * n, n, n) = data.M;
    if (k == steps) break;
    v2 = v + 0.5 * dt * a1;
    qs = q + 0.5 * dt * v;
    if (!stage(qs, v2, j + 1)) { *fail_time = (k + 0.5) * dt; return 2; }
    a2 = qdd;
    v3 = v + 0.5 * dt * a2;
    qs = q + 0.5 * dt * v2;
    if (!stage(qs, v3, j + 1)) { *fail_time = (k + 0.5) * dt; return 2; }
    a3 = qdd;
    v4 = v + dt * a3;
    qs = q + dt * v3;
    if (!stage(qs, v4, j + 2)) { *fail_time = (k + 1) * dt; return 2; }
    a4 = qdd;
    q = q + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
    v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    const double qmax = q.cwiseAbs().maxCoeff(), vmax = v.cwiseAbs().maxCoeff();
    if (!std::isfinite(qmax) || !std::isfinite(vmax) || qmax > bound || vmax > bound) {
      *fail_time = (k + 1) * dt;
      for (int i = 0; i < n; ++i) { q_out[(k + 1) * n + i] = q[i]; v_out[(k + 1) * n + i] = v[i]; }
      return 1;
    }
  }
  return 0;
}

// Bare Pinocchio cost, for benchmarks: `reps` calls of crba + nonLinearEffects.
double pdtilc_bare_calls(int njoints, const int* parents, const int* types, const double* axes,
                         const double* placements, const double* inertias, const double* gravity,
                         int n, const double* q_in, const double* v_in, int reps) {
  Model model;
  if (!build_model(model, njoints, parents, types, axes, placements, inertias, gravity)) return -1.0;
  Data data(model);
  Vec q = Eigen::Map<const Vec>(q_in, n), v = Eigen::Map<const Vec>(v_in, n);
  double acc = 0.0;
  for (int r = 0; r < reps; ++r) {
    q[0] += 1e-9;
    pinocchio::crba(model, data, q);
    pinocchio::nonLinearEffects(model, data, q, v);
    acc += data.M(0, 0) + data.nle[0];
  }
  return acc;
}

}  // extern "C"
