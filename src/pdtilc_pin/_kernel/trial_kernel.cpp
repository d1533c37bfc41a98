// One learning trial over Pinocchio's C++ API, for every law in the generic feedback form.
//
// The same algorithm as pdtilc_pin/simulate.py (the reference implementation), with the
// whole RK4 loop in C++. At each stage, with e = q − q_d and w = S0·exp(−α·t):
//   S  = ė + φ(e) − w,   R = −q̈_d + φ'(e)·ė + α·w
//   u0 = m(t) + Gs·S + Gr·R + Gp·e + Gd·ė [+ M(q)·(q̈_d + Cp·e + Cd·ė) + h(q, q̇)]
//   (M(q) − K)·q̈ = u0 + d − h(q, q̇),   u = u0 + K·q̈
// A diagonal K is folded into the articulated-body algorithm as a (negative) armature,
// so the loop is solved in O(n) with one ABA per stage; M(q) is formed only at the
// samples (for ρ). A full K falls back to crba + nonLinearEffects + LU.
// Bound with pybind11: arguments are typed and shape-checked, and the GIL is released
// while a trial runs.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <pybind11/pybind11.h>
#include <pybind11/numpy.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "surface.hpp"

namespace py = pybind11;

namespace {

using pinocchio::Data;
using pinocchio::Inertia;
using pinocchio::Model;
using pinocchio::SE3;
using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IntArray = py::array_t<int, py::array::c_style | py::array::forcecast>;
using Surface = pdtilc::Surface;

// Joint type codes shared with kernel.py.
enum JointCode { RX = 0, RY = 1, RZ = 2, RU = 3, PX = 4, PY = 5, PZ = 6, PU = 7 };

// A read-only view of a C-contiguous float64 array whose shape is checked against `shape`.
const double* checked(const Array& a, std::vector<py::ssize_t> shape, const char* name) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = a.shape(i) == shape[i];
  if (!ok) {
    std::string want = "(", got = "(";
    for (size_t i = 0; i < shape.size(); ++i) want += std::to_string(shape[i]) + (i + 1 < shape.size() ? ", " : "");
    for (py::ssize_t i = 0; i < a.ndim(); ++i) got += std::to_string(a.shape(i)) + (i + 1 < a.ndim() ? ", " : "");
    throw std::invalid_argument(std::string("kernel argument ") + name + " must have shape " + want + "), got " + got + ")");
  }
  return a.data();
}

Model build_model(const IntArray& parents_a, const IntArray& types_a, const Array& axes_a, const Array& placements_a,
                  const Array& inertias_a, const Array& gravity_a) {
  const auto nj = parents_a.shape(0);
  if (types_a.ndim() != 1 || types_a.shape(0) != nj) throw std::invalid_argument("kernel argument types must have shape (njoints,)");
  const int* parents = parents_a.data();
  const int* types = types_a.data();
  const double* axes = checked(axes_a, {nj, 3}, "axes");
  const double* placements = checked(placements_a, {nj, 12}, "placements");
  const double* inertias = checked(inertias_a, {nj, 10}, "inertias");
  const double* gravity = checked(gravity_a, {3}, "gravity");
  Model model;
  for (py::ssize_t i = 1; i < nj; ++i) {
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
      default: throw std::invalid_argument("unknown joint type code " + std::to_string(types[i]));
    }
    const double* in = inertias + 10 * i;
    Eigen::Matrix3d I;
    I << in[4], in[5], in[7], in[5], in[6], in[8], in[7], in[8], in[9];
    // Set, not append: the inertia is copied bit for bit from the Python model.
    model.inertias[id] = Inertia(in[0], Eigen::Vector3d(in[1], in[2], in[3]), I);
  }
  model.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
  return model;
}

bool is_zero(const Mat& m) { return m.cwiseAbs().maxCoeff() == 0.0; }
bool is_diagonal(const Mat& m) {
  Mat off = m;
  off.diagonal().setZero();
  return is_zero(off);
}

// The generic feedback form: the C++ twin of laws/base.py FeedbackForm.evaluate.
struct Form {
  Mat Gs, Gr, Gp, Gd, K, Cp, Cd;
  bool model_term;
  bool use_s, use_r, use_p, use_d, diag_k, use_k;
};

class Kernel {
 public:
  Kernel(const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
         const Array& inertias, const Array& gravity)
      : model_(build_model(parents, types, axes, placements, inertias, gravity)),
        solve_model_(model_),
        data_(model_),
        solve_data_(solve_model_) {}

  int nv() const { return model_.nv; }

  // One trial of the ideal (exact algebraic loop) mode. Returns (status, fail_time, outputs):
  // status 0 done, 1 diverged at fail_time, 2 M − K singular at fail_time.
  py::tuple run_ideal(const Array& qd_a, const Array& vd_a, const Array& ad_a, const Array& decay_a,
                      const Array& u_half_a, const Array& d_half_a, const Array& Gs, const Array& Gr,
                      const Array& Gp, const Array& Gd, const Array& K, const Array& Cp, const Array& Cd,
                      bool model_term, py::tuple surface, const Array& x0_a, int steps, double dt, double bound,
                      py::object rho_root) {
    const int n = model_.nv;
    const py::ssize_t half = 2 * static_cast<py::ssize_t>(steps) + 1;
    if (steps < 1) throw std::invalid_argument("kernel argument steps must be >= 1");
    const double* qd = checked(qd_a, {half, n}, "qd");
    const double* vd = checked(vd_a, {half, n}, "vd");
    const double* ad = checked(ad_a, {half, n}, "ad");
    const double* decay = checked(decay_a, {half}, "decay");
    const double* u_half = checked(u_half_a, {half, n}, "u_half");
    const double* d_half = checked(d_half_a, {half, n}, "d_half");
    const double* x0 = checked(x0_a, {2 * n}, "x0");
    Form f;
    const std::vector<std::pair<const Array*, Mat*>> mats = {{&Gs, &f.Gs}, {&Gr, &f.Gr}, {&Gp, &f.Gp}, {&Gd, &f.Gd},
                                                             {&K, &f.K},   {&Cp, &f.Cp}, {&Cd, &f.Cd}};
    const char* names[] = {"Gs", "Gr", "Gp", "Gd", "K", "Cp", "Cd"};
    for (size_t i = 0; i < mats.size(); ++i)
      *mats[i].second = Eigen::Map<const RowMat>(checked(*mats[i].first, {n, n}, names[i]), n, n);
    f.model_term = model_term;
    f.use_s = !is_zero(f.Gs);
    f.use_r = !is_zero(f.Gr);
    f.use_p = !is_zero(f.Gp);
    f.use_d = !is_zero(f.Gd);
    f.use_k = !is_zero(f.K);
    f.diag_k = is_diagonal(f.K);
    if (py::len(surface) != 6) throw std::invalid_argument("kernel argument surface must be (c, a, b, lam, alpha, eps)");
    const double eps = surface[5].cast<double>(), lam = surface[3].cast<double>();
    const Surface sf{surface[0].cast<double>(), surface[1].cast<double>(), surface[2].cast<double>(), lam,
                     surface[4].cast<double>(), std::pow(eps, lam)};

    const py::ssize_t rows = steps + 1;
    std::vector<Array> out;
    for (int i = 0; i < 8; ++i) out.emplace_back(Array({rows, static_cast<py::ssize_t>(n)}));
    // ρ: the eigenvalues μ of M⁻¹·R at every sample, as 1/eig(L·M·L) with L = R^(−1/2) (given).
    const bool want_mu = !rho_root.is_none();
    Mat L;
    if (want_mu) L = Eigen::Map<const RowMat>(checked(rho_root.cast<Array>(), {n, n}, "rho_root"), n, n);
    Array mu_a({rows, static_cast<py::ssize_t>(want_mu ? n : 0)});
    Array s0_a({static_cast<py::ssize_t>(n)});
    std::vector<double*> o;
    for (auto& a : out) o.push_back(a.mutable_data());
    double* mu_out = mu_a.mutable_data();
    double* s0_out = s0_a.mutable_data();
    for (double* a : o) std::fill(a, a + rows * n, 0.0);
    int status = 0;
    double fail_time = 0.0;
    {
      py::gil_scoped_release release;
      status = loop(f, sf, qd, vd, ad, decay, u_half, d_half, x0, steps, dt, bound, o, want_mu ? &L : nullptr, mu_out,
                    s0_out, fail_time);
    }
    py::dict arrays;
    const char* keys[] = {"q", "v", "qdd", "u", "e", "edot", "s", "sdot"};
    for (int i = 0; i < 8; ++i) arrays[keys[i]] = out[i];
    arrays["mu"] = mu_a;
    arrays["s0"] = s0_a;
    return py::make_tuple(status, fail_time, arrays);
  }

  // Bare Pinocchio cost, for benchmarks: `reps` calls of crba + nonLinearEffects.
  double bare_calls(const Array& q_a, const Array& v_a, int reps) {
    const int n = model_.nv;
    Vec q = Eigen::Map<const Vec>(checked(q_a, {n}, "q"), n), v = Eigen::Map<const Vec>(checked(v_a, {n}, "v"), n);
    double acc = 0.0;
    py::gil_scoped_release release;
    for (int r = 0; r < reps; ++r) {
      q[0] += 1e-9;
      pinocchio::crba(model_, data_, q);
      pinocchio::nonLinearEffects(model_, data_, q, v);
      acc += data_.M(0, 0) + data_.nle[0];
    }
    return acc;
  }

 private:
  Model model_, solve_model_;
  Data data_, solve_data_;

  int loop(const Form& f, const Surface& sf, const double* qd, const double* vd, const double* ad, const double* decay,
           const double* u_half, const double* d_half, const double* x0, int steps, double dt, double bound,
           const std::vector<double*>& o, const Mat* L, double* mu_out, double* s0_out, double& fail_time) {
    const int n = model_.nv;
    // K diagonal: (M − K)·q̈ = τ − h is ABA on the model with armature −diag(K).
    solve_model_.armature = -f.K.diagonal();
    // S0 = ė(0) + φ(e(0)), computed with the stage's own arithmetic so that S(0) = 0 exactly.
    Vec s0(n);
    for (int i = 0; i < n; ++i) {
      double phi0, dphi0;
      sf.phi(x0[i] - qd[i], phi0, dphi0);
      s0[i] = (x0[n + i] - vd[i]) + phi0;
      s0_out[i] = s0[i];
    }
    Vec e(n), ed(n), s(n), rest(n), u0(n), rhs(n), qdd(n), u(n), qs(n), aref(n);
    Mat A(n, n), sym(n, n);
    Eigen::PartialPivLU<Mat> lu(n);
    Eigen::SelfAdjointEigenSolver<Mat> eig(n);

    // One stage at half-grid index j: q̈ into qdd; e, ed, s, rest, u0 filled.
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
      u0 = Eigen::Map<const Vec>(u_half + j * n, n);
      if (f.use_s) u0.noalias() += f.Gs * s;
      if (f.use_r) u0.noalias() += f.Gr * rest;
      if (f.use_p) u0.noalias() += f.Gp * e;
      if (f.use_d) u0.noalias() += f.Gd * ed;
      if (f.model_term) {
        aref = Eigen::Map<const Vec>(adj, n);
        aref.noalias() += f.Cp * e;
        aref.noalias() += f.Cd * ed;
        u0 += pinocchio::rnea(model_, data_, q, v, aref);
      }
      for (int i = 0; i < n; ++i) rhs[i] = u0[i] + d_half[j * n + i];
      if (f.diag_k) {
        // Non-finite values propagate to the divergence check, as in the numpy engine.
        qdd = pinocchio::aba(solve_model_, solve_data_, q, v, rhs);
        return true;
      }
      pinocchio::crba(model_, data_, q);
      data_.M.triangularView<Eigen::StrictlyLower>() = data_.M.transpose();
      pinocchio::nonLinearEffects(model_, data_, q, v);
      A = data_.M - f.K;
      rhs -= data_.nle;
      lu.compute(A);
      if (!(std::abs(lu.determinant()) > 0.0)) return false;
      qdd = lu.solve(rhs);
      return true;
    };

    Vec q = Eigen::Map<const Vec>(x0, n), v = Eigen::Map<const Vec>(x0 + n, n);
    Vec a1(n), a2(n), a3(n), a4(n), v2(n), v3(n), v4(n);
    for (int k = 0; k <= steps; ++k) {
      const int j = 2 * k;
      if (!stage(q, v, j)) { fail_time = k * dt; return 2; }
      a1 = qdd;
      u = u0;
      if (f.use_k) u.noalias() += f.K * a1;
      for (int i = 0; i < n; ++i) {
        const long idx = static_cast<long>(k) * n + i;
        o[0][idx] = q[i]; o[1][idx] = v[i]; o[2][idx] = a1[i]; o[3][idx] = u[i];
        o[4][idx] = e[i]; o[5][idx] = ed[i]; o[6][idx] = s[i]; o[7][idx] = rest[i] + a1[i];
      }
      // μ = eig(M⁻¹·R) at the sample, for ρ (the ABA route never forms M otherwise).
      if (L != nullptr) {
        pinocchio::crba(model_, data_, q);
        data_.M.triangularView<Eigen::StrictlyLower>() = data_.M.transpose();
        sym.noalias() = (*L) * data_.M * (*L);
        eig.compute(sym, Eigen::EigenvaluesOnly);
        for (int i = 0; i < n; ++i) mu_out[static_cast<long>(k) * n + i] = 1.0 / eig.eigenvalues()[n - 1 - i];
      }
      if (k == steps) break;
      v2 = v + 0.5 * dt * a1;
      qs = q + 0.5 * dt * v;
      if (!stage(qs, v2, j + 1)) { fail_time = (k + 0.5) * dt; return 2; }
      a2 = qdd;
      v3 = v + 0.5 * dt * a2;
      qs = q + 0.5 * dt * v2;
      if (!stage(qs, v3, j + 1)) { fail_time = (k + 0.5) * dt; return 2; }
      a3 = qdd;
      v4 = v + dt * a3;
      qs = q + dt * v3;
      if (!stage(qs, v4, j + 2)) { fail_time = (k + 1) * dt; return 2; }
      a4 = qdd;
      q = q + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
      v = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
      const double qmax = q.cwiseAbs().maxCoeff(), vmax = v.cwiseAbs().maxCoeff();
      if (!std::isfinite(qmax) || !std::isfinite(vmax) || qmax > bound || vmax > bound) {
        fail_time = (k + 1) * dt;
        for (int i = 0; i < n; ++i) {
          o[0][(k + 1) * n + i] = q[i];
          o[1][(k + 1) * n + i] = v[i];
        }
        return 1;
      }
    }
    return 0;
  }
};

}  // namespace

PYBIND11_MODULE(_trial_kernel, m) {
  m.doc() = "pdtilc_pin's compiled trial kernel (RK4 over Pinocchio's C++ API)";
  py::class_<Kernel>(m, "Kernel")
      .def(py::init<const IntArray&, const IntArray&, const Array&, const Array&, const Array&, const Array&>(),
           py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"), py::arg("inertias"),
           py::arg("gravity"))
      .def_property_readonly("nv", &Kernel::nv)
      .def("run_ideal", &Kernel::run_ideal, py::arg("qd"), py::arg("vd"), py::arg("ad"), py::arg("decay"),
           py::arg("u_half"), py::arg("d_half"), py::arg("Gs"), py::arg("Gr"), py::arg("Gp"), py::arg("Gd"),
           py::arg("K"), py::arg("Cp"), py::arg("Cd"), py::arg("model_term"), py::arg("surface"), py::arg("x0"),
           py::arg("steps"), py::arg("dt"), py::arg("bound"), py::arg("rho_root") = py::none())
      .def("bare_calls", &Kernel::bare_calls, py::arg("q"), py::arg("v"), py::arg("reps"));
}
