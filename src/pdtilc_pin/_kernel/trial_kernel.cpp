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
//
// run_digital is the digital mode (the C++ twin of pdtilc_pin/sampled.py and controller.py):
// every period Tc the controller reads quantised, noisy, delayed measurements, estimates q̈
// by a backward difference of q̇ (optionally low-passed), evaluates the same generic form on
// the controller's model (model_), saturates, and the plant (plant_model_, set_plant) is
// integrated with RK4 `substeps` times per period under the held, actuator-delayed torque.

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

  // The plant of the digital mode (default: the controller's model).
  void set_plant(const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
                 const Array& inertias, const Array& gravity) {
    plant_model_ = build_model(parents, types, axes, placements, inertias, gravity);
    if (plant_model_.nv != model_.nv) throw std::invalid_argument("the plant must have as many joints as the model");
    plant_data_ = Data(plant_model_);
  }

  // One trial of the digital mode. Returns (status, fail_time, outputs): status 0 done,
  // 1 the plant diverged at fail_time, 3 the torque turned non-finite at fail_time.
  py::tuple run_digital(const Array& qd_a, const Array& vd_a, const Array& ad_a, const Array& decay_a,
                        const Array& memory_a, const Array& d_stage_a, const Array& noise_q_a,
                        const Array& noise_v_a, const Array& Gs, const Array& Gr, const Array& Gp,
                        const Array& Gd, const Array& K, const Array& Cp, const Array& Cd, bool model_term,
                        py::tuple surface, const Array& x0_a, int steps, double dt, int substeps,
                        int sensor_delay, int actuator_delay, double encoder_step, bool filtered, double beta,
                        const Array& limit_a, double bound) {
    const int n = model_.nv;
    if (steps < 1 || substeps < 1 || sensor_delay < 0 || actuator_delay < 0)
      throw std::invalid_argument("kernel arguments steps, substeps must be >= 1 and the delays >= 0");
    const py::ssize_t rows = steps + 1;
    const py::ssize_t stages = 2 * static_cast<py::ssize_t>(steps) * substeps + 1;
    DigitalInputs in;
    in.qd = checked(qd_a, {rows, n}, "qd");
    in.vd = checked(vd_a, {rows, n}, "vd");
    in.ad = checked(ad_a, {rows, n}, "ad");
    in.decay = checked(decay_a, {rows}, "decay");
    in.memory = checked(memory_a, {rows, n}, "memory");
    in.d_stage = checked(d_stage_a, {stages, n}, "d_stage");
    in.noise_q = checked(noise_q_a, {rows, n}, "noise_q");
    in.noise_v = checked(noise_v_a, {rows, n}, "noise_v");
    in.x0 = checked(x0_a, {2 * n}, "x0");
    in.limit = checked(limit_a, {n}, "limit");
    in.steps = steps;
    in.substeps = substeps;
    in.sensor_delay = sensor_delay;
    in.actuator_delay = actuator_delay;
    in.dt = dt;
    in.encoder_step = encoder_step;
    in.filtered = filtered;
    in.beta = beta;
    in.bound = bound;
    const Form f = make_form(Gs, Gr, Gp, Gd, K, Cp, Cd, model_term, n);
    const Surface sf = make_surface(surface);

    std::vector<Array> out;
    for (int i = 0; i < 11; ++i) out.emplace_back(Array({rows, static_cast<py::ssize_t>(n)}));
    Array mass({rows, static_cast<py::ssize_t>(n), static_cast<py::ssize_t>(n)});
    Array s0_a({static_cast<py::ssize_t>(n)});
    std::vector<double*> o;
    for (auto& a : out) o.push_back(a.mutable_data());
    for (double* a : o) std::fill(a, a + rows * n, 0.0);
    double* M_out = mass.mutable_data();
    std::fill(M_out, M_out + rows * n * n, 0.0);
    int status = 0;
    double fail_time = 0.0;
    {
      py::gil_scoped_release release;
      status = digital_loop(f, sf, in, o, M_out, s0_a.mutable_data(), fail_time);
    }
    py::dict arrays;
    const char* keys[] = {"q", "v", "qdd", "u", "e", "edot", "s", "sdot", "q_true", "v_true", "torque"};
    for (int i = 0; i < 11; ++i) arrays[keys[i]] = out[i];
    arrays["mass"] = mass;
    arrays["s0"] = s0_a;
    return py::make_tuple(status, fail_time, arrays);
  }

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
    const Form f = make_form(Gs, Gr, Gp, Gd, K, Cp, Cd, model_term, n);
    const Surface sf = make_surface(surface);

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
  Model plant_model_ = model_;
  Data plant_data_ = Data(model_);

  struct DigitalInputs {
    const double *qd, *vd, *ad, *decay, *memory, *d_stage, *noise_q, *noise_v, *x0, *limit;
    int steps, substeps, sensor_delay, actuator_delay;
    double dt, encoder_step, beta, bound;
    bool filtered;
  };

  static Form make_form(const Array& Gs, const Array& Gr, const Array& Gp, const Array& Gd, const Array& K,
                        const Array& Cp, const Array& Cd, bool model_term, int n) {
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
    return f;
  }

  static Surface make_surface(const py::tuple& surface) {
    if (py::len(surface) != 6) throw std::invalid_argument("kernel argument surface must be (c, a, b, lam, alpha, eps)");
    const double eps = surface[5].cast<double>(), lam = surface[3].cast<double>();
    return Surface{surface[0].cast<double>(), surface[1].cast<double>(), surface[2].cast<double>(), lam,
                   surface[4].cast<double>(), std::pow(eps, lam)};
  }

  int digital_loop(const Form& f, const Surface& sf, const DigitalInputs& in, const std::vector<double*>& o,
                   double* M_out, double* s0_out, double& fail_time) {
    const int n = model_.nv, steps = in.steps, sub = in.substeps;
    const double dt = in.dt, h = dt / sub;
    Vec q = Eigen::Map<const Vec>(in.x0, n), v = Eigen::Map<const Vec>(in.x0 + n, n);
    Vec qm(n), vm(n), e(n), ed(n), s(n), rest(n), a(n), a_prev = Vec::Zero(n), v_prev = Vec::Zero(n), s0(n);
    Vec u(n), aref(n), tau(n), rhs(n), a1(n), a2(n), a3(n), a4(n), v2(n), v3(n), v4(n);
    double* tq = o[8];
    double* tv = o[9];
    for (int i = 0; i <= steps; ++i) {
      const long row = static_cast<long>(i) * n;
      for (int j = 0; j < n; ++j) { tq[row + j] = q[j]; tv[row + j] = v[j]; }
      // Sensors: the state ds samples ago, quantised, plus noise.
      const long src = static_cast<long>(std::max(i - in.sensor_delay, 0)) * n;
      for (int j = 0; j < n; ++j) {
        double qj = tq[src + j];
        if (in.encoder_step > 0.0) qj = std::nearbyint(qj / in.encoder_step) * in.encoder_step;
        qm[j] = qj + in.noise_q[row + j];
        vm[j] = tv[src + j] + in.noise_v[row + j];
      }
      // The controller's step (controller.py: Controller.step).
      for (int j = 0; j < n; ++j) {
        e[j] = qm[j] - in.qd[row + j];
        ed[j] = vm[j] - in.vd[row + j];
      }
      if (i == 0) {
        for (int j = 0; j < n; ++j) {
          double phi0, dphi0;
          sf.phi(e[j], phi0, dphi0);
          s0[j] = ed[j] + phi0;
          s0_out[j] = s0[j];
        }
        a.setZero();
      } else {
        for (int j = 0; j < n; ++j) {
          const double raw = (vm[j] - v_prev[j]) / dt;
          a[j] = in.filtered ? a_prev[j] + in.beta * (raw - a_prev[j]) : raw;
        }
      }
      a_prev = a;
      v_prev = vm;
      for (int j = 0; j < n; ++j) {
        double phi, dphi;
        sf.phi(e[j], phi, dphi);
        const double w = s0[j] * in.decay[i];
        s[j] = ed[j] + phi - w;
        rest[j] = -in.ad[row + j] + dphi * ed[j] + sf.alpha * w;
      }
      u = Eigen::Map<const Vec>(in.memory + row, n);
      if (f.use_s) u.noalias() += f.Gs * s;
      if (f.use_r) u.noalias() += f.Gr * rest;
      if (f.use_p) u.noalias() += f.Gp * e;
      if (f.use_d) u.noalias() += f.Gd * ed;
      if (f.model_term) {
        aref = Eigen::Map<const Vec>(in.ad + row, n);
        aref.noalias() += f.Cp * e;
        aref.noalias() += f.Cd * ed;
        u += pinocchio::rnea(model_, data_, qm, vm, aref);
      }
      if (f.use_k) u.noalias() += f.K * a;
      pinocchio::crba(model_, data_, qm);
      data_.M.triangularView<Eigen::StrictlyLower>() = data_.M.transpose();
      Eigen::Map<Mat>(M_out + static_cast<long>(i) * n * n, n, n) = data_.M;
      if (!u.allFinite()) { fail_time = i * dt; return 3; }
      for (int j = 0; j < n; ++j) u[j] = std::min(std::max(u[j], -in.limit[j]), in.limit[j]);
      const double* rec[] = {qm.data(), vm.data(), a.data(), u.data(), e.data(), ed.data(), s.data()};
      for (int k = 0; k < 7; ++k)
        for (int j = 0; j < n; ++j) o[k][row + j] = rec[k][j];
      for (int j = 0; j < n; ++j) o[7][row + j] = rest[j] + a[j];
      if (i == steps) break;
      // The actuators: the command da periods ago, saturated, held over the period.
      if (i >= in.actuator_delay) {
        const long crow = static_cast<long>(i - in.actuator_delay) * n;
        for (int j = 0; j < n; ++j) tau[j] = std::min(std::max(o[3][crow + j], -in.limit[j]), in.limit[j]);
      } else {
        tau.setZero();
      }
      for (int j = 0; j < n; ++j) o[10][row + j] = tau[j];
      // The plant: RK4 substeps under τ + d at the stage times.
      for (int k = 0; k < sub; ++k) {
        const long st = (2L * i * sub + 2L * k) * n;
        const Eigen::Map<const Vec> d0(in.d_stage + st, n), d1(in.d_stage + st + n, n), d2(in.d_stage + st + 2 * n, n);
        rhs = tau + d0;
        a1 = pinocchio::aba(plant_model_, plant_data_, q, v, rhs);
        v2 = v + 0.5 * h * a1;
        rhs = tau + d1;
        a2 = pinocchio::aba(plant_model_, plant_data_, Vec(q + 0.5 * h * v), v2, rhs);
        v3 = v + 0.5 * h * a2;
        a3 = pinocchio::aba(plant_model_, plant_data_, Vec(q + 0.5 * h * v2), v3, rhs);
        v4 = v + h * a3;
        rhs = tau + d2;
        a4 = pinocchio::aba(plant_model_, plant_data_, Vec(q + h * v3), v4, rhs);
        q = q + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4);
        v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
      }
      const double qmax = q.cwiseAbs().maxCoeff(), vmax = v.cwiseAbs().maxCoeff();
      if (!std::isfinite(qmax) || !std::isfinite(vmax) || qmax > in.bound || vmax > in.bound) {
        fail_time = (i + 1) * dt;
        const long next = static_cast<long>(i + 1) * n;
        for (int j = 0; j < n; ++j) { tq[next + j] = q[j]; tv[next + j] = v[j]; }
        return 1;
      }
    }
    return 0;
  }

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
      .def("set_plant", &Kernel::set_plant, py::arg("parents"), py::arg("types"), py::arg("axes"),
           py::arg("placements"), py::arg("inertias"), py::arg("gravity"))
      .def("run_digital", &Kernel::run_digital, py::arg("qd"), py::arg("vd"), py::arg("ad"), py::arg("decay"),
           py::arg("memory"), py::arg("d_stage"), py::arg("noise_q"), py::arg("noise_v"), py::arg("Gs"),
           py::arg("Gr"), py::arg("Gp"), py::arg("Gd"), py::arg("K"), py::arg("Cp"), py::arg("Cd"),
           py::arg("model_term"), py::arg("surface"), py::arg("x0"), py::arg("steps"), py::arg("dt"),
           py::arg("substeps"), py::arg("sensor_delay"), py::arg("actuator_delay"), py::arg("encoder_step"),
           py::arg("filtered"), py::arg("beta"), py::arg("limit"), py::arg("bound"))
      .def("bare_calls", &Kernel::bare_calls, py::arg("q"), py::arg("v"), py::arg("reps"));
}
