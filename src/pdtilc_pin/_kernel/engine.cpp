// One learning trial over Pinocchio's C++ API: the ideal and the digital mode, one loop each
// over the same parts (the C++ twin of pdtilc_pin/simulate.py, sampled.py and controller.py).
//
// At each evaluation of the law, with e = q − q_d and w = S0·exp(−α·t):
//   S  = ė + φ(e) − w,   R = −q̈_d + φ'(e)·ė + α·w                       (signals)
//   u0 = m(t) + Gs·S + Gr·R + Gp·e + Gd·ė [+ RNEA(q, q̇, q̈_d + Cp·e + Cd·ė)]  (feedback)
// Ideal mode, at every RK4 stage: (M(q) − K)·q̈ = u0 + d − h(q, q̇), u = u0 + K·q̈. A diagonal K
// is folded into the articulated-body algorithm as the armature −diag(K), so a stage costs one
// ABA (plus one RNEA for a law with the model bracket); a full K falls back to crba +
// nonLinearEffects + LU.
// Digital mode, every period Tc: the controller reads quantised, noisy, delayed measurements,
// estimates q̈ by a backward difference of q̇ (optionally low-passed), u = u0 + K·q̈ saturated;
// the plant is integrated with RK4 `substeps` times per period under the held, actuator-delayed
// torque (one ABA of the plant per stage).
// Both modes form M(q) only at the samples, and only for a law whose ρ is a function of
// μ = eig(M⁻¹·R) (Form::measure_mu).
//
// Every Pinocchio call goes through Eigen::Ref<const VectorXd> arguments: those are the
// instantiations libpinocchio_default already holds (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION),
// so this unit compiles none of the algorithms, only calls them.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <chrono>
#include <cmath>
#include <ctime>
#include <limits>
#include <stdexcept>

#include "engine.hpp"
#include "model.hpp"
#include "loop.hpp"

namespace pdtilc {

namespace {

using Clock = std::chrono::steady_clock;


// μ = eig(M⁻¹·R) at q into mu (n values, ascending), as 1/eig(L·M·L), L = R^(−1/2); its time into calls.mu_seconds.
void measure_mu(const Form& f, const Model& model, Data& data, const Vec& q, double* mu, Work& w, Result& calls) {
  const auto t0 = Clock::now();
  eigen_mu(f, model, data, q, mu, w, calls);
  calls.mu_seconds += std::chrono::duration<double>(Clock::now() - t0).count();
}

bool diverged(const Vec& q, const Vec& v, double bound) {
  const double qmax = q.cwiseAbs().maxCoeff(), vmax = v.cwiseAbs().maxCoeff();
  return !std::isfinite(qmax) || !std::isfinite(vmax) || qmax > bound || vmax > bound;
}

// The RK4 step's stage vectors.
struct RK4 {
  Vec a1, a2, a3, a4, v2, v3, v4, qs;
  explicit RK4(int n)
      : a1(Vec::Zero(n)), a2(Vec::Zero(n)), a3(Vec::Zero(n)), a4(Vec::Zero(n)), v2(Vec::Zero(n)), v3(Vec::Zero(n)),
        v4(Vec::Zero(n)), qs(Vec::Zero(n)) {}
};

// One RK4 step of q̈ = accel(stage, q_s, q̇_s, out) from (q, q̇), with b.a1 = q̈(q, q̇) already known;
// stages 1 and 2 at t + h/2, stage 3 at t + h. Returns 0, or the stage whose accel failed.
template <class Accel>
inline int rk4_step(Vec& q, Vec& v, double h, RK4& b, Accel&& accel) {
  b.v2 = v + 0.5 * h * b.a1;
  b.qs = q + 0.5 * h * v;
  if (!accel(1, b.qs, b.v2, b.a2)) return 1;
  b.v3 = v + 0.5 * h * b.a2;
  b.qs = q + 0.5 * h * b.v2;
  if (!accel(2, b.qs, b.v3, b.a3)) return 2;
  b.v4 = v + h * b.a3;
  b.qs = q + h * b.v3;
  if (!accel(3, b.qs, b.v4, b.a4)) return 3;
  q = q + h / 6.0 * (v + 2.0 * b.v2 + 2.0 * b.v3 + b.v4);
  v = v + h / 6.0 * (b.a1 + 2.0 * b.a2 + 2.0 * b.a3 + b.a4);
  return 0;
}

// CPU time of the calling thread [s]: what a benchmark on a shared machine can compare (the time
// the thread waits for a core while other processes run is not counted).
double thread_seconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace

pinocchio::Model build_model(const ModelSpec& s) {
  Model model;
  for (long i = 1; i < s.njoints; ++i) {
    const double* pl = s.placements + 12 * i;
    Eigen::Matrix3d R;
    R << pl[0], pl[1], pl[2], pl[3], pl[4], pl[5], pl[6], pl[7], pl[8];
    const SE3 placement(R, Eigen::Vector3d(pl[9], pl[10], pl[11]));
    const Eigen::Vector3d axis(s.axes[3 * i], s.axes[3 * i + 1], s.axes[3 * i + 2]);
    const std::string name = "j" + std::to_string(i);
    const auto parent = static_cast<pinocchio::JointIndex>(s.parents[i]);
    pinocchio::JointModel joint;
    switch (s.types[i]) {
      case RX: joint = pinocchio::JointModelRX(); break;
      case RY: joint = pinocchio::JointModelRY(); break;
      case RZ: joint = pinocchio::JointModelRZ(); break;
      case RU: joint = pinocchio::JointModelRevoluteUnaligned(axis); break;
      case PX: joint = pinocchio::JointModelPX(); break;
      case PY: joint = pinocchio::JointModelPY(); break;
      case PZ: joint = pinocchio::JointModelPZ(); break;
      case PU: joint = pinocchio::JointModelPrismaticUnaligned(axis); break;
      default: throw std::invalid_argument("unknown joint type code " + std::to_string(s.types[i]));
    }
    const pinocchio::JointIndex id = model.addJoint(parent, joint, placement, name);
    const double* in = s.inertias + 10 * i;
    Eigen::Matrix3d I;
    I << in[4], in[5], in[7], in[5], in[6], in[8], in[7], in[8], in[9];
    // Set, not append: the inertia is copied bit for bit from the Python model.
    model.inertias[id] = Inertia(in[0], Eigen::Vector3d(in[1], in[2], in[3]), I);
  }
  model.gravity.linear(Eigen::Vector3d(s.gravity[0], s.gravity[1], s.gravity[2]));
  return model;
}

Gain::Gain(const Mat& m) {
  used = m.cwiseAbs().maxCoeff() != 0.0;
  Mat off = m;
  off.diagonal().setZero();
  diagonal = off.cwiseAbs().maxCoeff() == 0.0;
  diag = m.diagonal();
  if (!diagonal) full = m;
}

Form::Form(const Mat& gs, const Mat& gr, const Mat& gp, const Mat& gd, const Mat& k, const Mat& cp, const Mat& cd,
           bool model_term, const Mat* rho_root)
    : n(static_cast<int>(k.rows())),
      Gs(gs), Gr(gr), Gp(gp), Gd(gd), K(k), Cp(cp), Cd(cd), Kfull(k), model(model_term),
      measure_mu(rho_root != nullptr) {
  if (measure_mu) {
    root = *rho_root;
    Mat off = root;
    off.diagonal().setZero();
    diag_root = off.cwiseAbs().maxCoeff() == 0.0;
    root_diag = root.diagonal();
  }
}

struct Engine::Impl {
  Model model, solve_model;
  Data data, solve_data;
  std::unique_ptr<Model> plant_model;  // null: the plant is the model itself
  std::unique_ptr<Data> plant_data;
  // The plant's joint friction f_p(q̇) = damping∘q̇ + friction∘tanh(q̇/width) (none when empty).
  Vec damping, friction;
  double friction_width = 1.0;

  explicit Impl(const ModelSpec& s)
      : model(build_model(s)),
        solve_model(build_model(s)),
        data(model),
        solve_data(solve_model),
        plant_data(std::make_unique<Data>(model)) {}

  const Model& plant() const { return plant_model ? *plant_model : model; }
};

Engine::Engine(const ModelSpec& model) : impl_(std::make_unique<Impl>(model)) {}
Engine::~Engine() = default;

int Engine::nv() const { return impl_->model.nv; }

void Engine::set_plant(const ModelSpec& plant) {
  auto m = std::make_unique<Model>(build_model(plant));
  if (m->nv != impl_->model.nv) throw std::invalid_argument("the plant must have as many joints as the model");
  impl_->plant_data = std::make_unique<Data>(*m);
  impl_->plant_model = std::move(m);
}

void Engine::set_plant_friction(const Vec& damping, const Vec& friction, double width) {
  const int n = impl_->model.nv;
  if (damping.size() != n || friction.size() != n || !(width > 0.0))
    throw std::invalid_argument("plant damping and friction need one value per joint and the width must be > 0");
  const bool any = damping.cwiseAbs().maxCoeff() != 0.0 || friction.cwiseAbs().maxCoeff() != 0.0;
  impl_->damping = any ? damping : Vec();
  impl_->friction = any ? friction : Vec();
  impl_->friction_width = width;
}

Result Engine::run_ideal(const Form& f, const Surface& sf, const Inputs& in, const Outputs& o) {
  const double t0 = thread_seconds();
  Impl& m = *impl_;
  const int n = m.model.nv, steps = in.steps;
  const double dt = in.dt;
  Result r;
  // K diagonal: (M − K)·q̈ = τ − h is ABA on the model with armature −diag(K).
  m.solve_model.armature = f.K.used && f.K.diagonal ? Vec(-f.K.diag) : Vec(Vec::Zero(n));
  const bool by_aba = f.K.diagonal;
  // S0 = ė(0) + φ(e(0)), with the stage's own arithmetic so that S(0) = 0 exactly.
  Vec s0(n);
  for (int i = 0; i < n; ++i) {
    double phi0, dphi0;
    sf.phi(in.x0[i] - in.qd[i], phi0, dphi0);
    s0[i] = (in.x0[n + i] - in.vd[i]) + phi0;
    o.s0[i] = s0[i];
  }
  Work w(n);
  Mat A(n, n);

  // One stage at half-grid index j: q̈ into w.qdd (S and R only where the form or the record needs them).
  auto stage = [&](const Vec& q, const Vec& v, long j, bool sample) -> bool {
    signals(sf, sample || f.uses_surface(), in.qd + j * n, in.vd + j * n, in.ad + j * n, in.decay[j], s0, q, v, w);
    feedback(f, in.memory + j * n, in.ad + j * n, m.model, m.data, q, v, w, r);
    w.rhs = w.u0 + Eigen::Map<const Vec>(in.disturbance + j * n, n);
    if (by_aba) {
      // Non-finite values propagate to the divergence check, as in the numpy engine.
      w.qdd = call_aba(m.solve_model, m.solve_data, q, v, w.rhs);
      ++r.aba;
      return true;
    }
    A = call_crba(m.model, m.data, q) - f.Kfull;
    w.rhs -= call_nle(m.model, m.data, q, v);
    ++r.crba;
    ++r.nle;
    w.lu.compute(A);
    if (!(std::abs(w.lu.determinant()) > 0.0)) return false;
    w.qdd = w.lu.solve(w.rhs);
    return true;
  };

  Vec q = Eigen::Map<const Vec>(in.x0, n), v = Eigen::Map<const Vec>(in.x0 + n, n);
  RK4 b(n);
  for (int k = 0; k <= steps; ++k) {
    const long j = 2L * k;
    if (!stage(q, v, j, true)) {
      r.status = 2;
      r.fail_time = k * dt;
      break;
    }
    b.a1 = w.qdd;
    const long row = static_cast<long>(k) * n;
    for (int i = 0; i < n; ++i) {
      double u = w.u0[i];
      if (f.K.used) u += f.K.diagonal ? f.K.diag[i] * b.a1[i] : (f.K.full.row(i) * b.a1)(0);
      o.rows[0][row + i] = q[i];
      o.rows[1][row + i] = v[i];
      o.rows[2][row + i] = b.a1[i];
      o.rows[3][row + i] = u;
      o.rows[4][row + i] = w.e[i];
      o.rows[5][row + i] = w.ed[i];
      o.rows[6][row + i] = w.s[i];
      o.rows[7][row + i] = w.rest[i] + b.a1[i];
    }
    if (f.measure_mu) measure_mu(f, m.model, m.data, q, o.mu + row, w, r);
    if (k == steps) break;
    const int failed = rk4_step(q, v, dt, b, [&](int s, const Vec& qs, const Vec& vs, Vec& a) {
      const bool ok = stage(qs, vs, j + (s == 3 ? 2 : 1), false);
      a = w.qdd;
      return ok;
    });
    if (failed) {
      r.status = 2;
      r.fail_time = (k + (failed == 3 ? 1.0 : 0.5)) * dt;
      break;
    }
    if (diverged(q, v, in.bound)) {
      r.status = 1;
      r.fail_time = (k + 1) * dt;
      for (int i = 0; i < n; ++i) {
        o.rows[0][row + n + i] = q[i];
        o.rows[1][row + n + i] = v[i];
      }
      break;
    }
  }
  r.seconds = thread_seconds() - t0;
  return r;
}

Result Engine::run_digital(const Form& f, const Surface& sf, const Hardware& hw, const Inputs& in, const Outputs& o) {
  const double t0 = thread_seconds();
  Impl& m = *impl_;
  const Model& plant_model = m.plant();
  Data& plant_data = *m.plant_data;
  const int n = m.model.nv, steps = in.steps, sub = hw.substeps;
  const double dt = in.dt, h = dt / sub;
  Result r;
  Work w(n);
  RK4 b(n);
  Vec q = Eigen::Map<const Vec>(in.x0, n), v = Eigen::Map<const Vec>(in.x0 + n, n);
  // rhs −= damping∘q̇ + friction∘tanh(q̇/width) (sim/plant.py PinocchioPlant.joint_friction).
  const bool friction_on = m.damping.size() == n;
  const double inv_width = 1.0 / m.friction_width;
  auto plant_friction = [&](const Vec& vs, Vec& rhs) {
    for (int j = 0; j < n; ++j) rhs[j] -= m.damping[j] * vs[j] + m.friction[j] * std::tanh(vs[j] * inv_width);
  };
  Vec qm(n), vm(n), a = Vec::Zero(n), a_prev = Vec::Zero(n), v_prev = Vec::Zero(n), s0 = Vec::Zero(n), u(n), tau(n);
  double* tq = o.rows[8];
  double* tv = o.rows[9];
  for (int i = 0; i <= steps; ++i) {
    const long row = static_cast<long>(i) * n;
    for (int j = 0; j < n; ++j) {
      tq[row + j] = q[j];
      tv[row + j] = v[j];
    }
    // Sensors: the state ds samples ago, quantised, plus noise.
    const long src = static_cast<long>(std::max(i - hw.sensor_delay, 0)) * n;
    for (int j = 0; j < n; ++j) {
      double qj = tq[src + j];
      if (hw.encoder_step > 0.0) qj = std::nearbyint(qj / hw.encoder_step) * hw.encoder_step;
      qm[j] = qj + in.noise_q[row + j];
      vm[j] = tv[src + j] + in.noise_v[row + j];
    }
    // The controller's step (controller.py: Controller.step).
    if (i == 0) {
      for (int j = 0; j < n; ++j) {
        double phi0, dphi0;
        sf.phi(qm[j] - in.qd[j], phi0, dphi0);
        s0[j] = (vm[j] - in.vd[j]) + phi0;
        o.s0[j] = s0[j];
      }
      a.setZero();
    } else {
      for (int j = 0; j < n; ++j) {
        const double raw = (vm[j] - v_prev[j]) / dt;
        a[j] = hw.filtered ? a_prev[j] + hw.beta * (raw - a_prev[j]) : raw;
      }
    }
    a_prev = a;
    v_prev = vm;
    signals(sf, true, in.qd + row, in.vd + row, in.ad + row, in.decay[i], s0, qm, vm, w);
    feedback(f, in.memory + row, in.ad + row, m.model, m.data, qm, vm, w, r);
    u = w.u0;
    f.K.add(u, a);
    if (f.measure_mu) measure_mu(f, m.model, m.data, qm, o.mu + row, w, r);
    if (!u.allFinite()) {
      r.status = 3;
      r.fail_time = i * dt;
      break;
    }
    for (int j = 0; j < n; ++j) u[j] = std::min(std::max(u[j], -hw.limit[j]), hw.limit[j]);
    for (int j = 0; j < n; ++j) {
      o.rows[0][row + j] = qm[j];
      o.rows[1][row + j] = vm[j];
      o.rows[2][row + j] = a[j];
      o.rows[3][row + j] = u[j];
      o.rows[4][row + j] = w.e[j];
      o.rows[5][row + j] = w.ed[j];
      o.rows[6][row + j] = w.s[j];
      o.rows[7][row + j] = w.rest[j] + a[j];
    }
    if (i == steps) break;
    // The actuators: the command da periods ago, saturated, held over the period.
    if (i >= hw.actuator_delay) {
      const long crow = static_cast<long>(i - hw.actuator_delay) * n;
      for (int j = 0; j < n; ++j) tau[j] = std::min(std::max(o.rows[3][crow + j], -hw.limit[j]), hw.limit[j]);
    } else {
      tau.setZero();
    }
    for (int j = 0; j < n; ++j) o.rows[10][row + j] = tau[j];
    // The plant: RK4 substeps under τ + d − f_p(q̇) at the stage times.
    for (int k = 0; k < sub; ++k) {
      const double* d = in.disturbance + (2L * i * sub + 2L * k) * n;
      w.rhs = tau + Eigen::Map<const Vec>(d, n);
      if (friction_on) plant_friction(v, w.rhs);
      b.a1 = call_aba(plant_model, plant_data, q, v, w.rhs);
      ++r.aba;
      rk4_step(q, v, h, b, [&](int s, const Vec& qs, const Vec& vs, Vec& out) {
        w.rhs = tau + Eigen::Map<const Vec>(d + (s == 3 ? 2 : 1) * n, n);
        if (friction_on) plant_friction(vs, w.rhs);
        out = call_aba(plant_model, plant_data, qs, vs, w.rhs);
        ++r.aba;
        return true;
      });
    }
    if (diverged(q, v, in.bound)) {
      r.status = 1;
      r.fail_time = (i + 1) * dt;
      for (int j = 0; j < n; ++j) {
        tq[row + n + j] = q[j];
        tv[row + n + j] = v[j];
      }
      break;
    }
  }
  r.seconds = thread_seconds() - t0;
  return r;
}

std::vector<std::pair<std::string, double>> Engine::time_terms(const double* q_in, const double* v_in, long reps,
                                                                int repeats) {
  Impl& m = *impl_;
  const int n = m.model.nv;
  Vec q = Eigen::Map<const Vec>(q_in, n), v = Eigen::Map<const Vec>(v_in, n);
  const Vec a = Vec::Constant(n, 0.1), tau = Vec::Constant(n, 0.2);
  m.solve_model.armature.setZero();
  Work w(n);
  double sink = 0.0;
  auto best = [&](auto&& body) {
    double top = std::numeric_limits<double>::infinity();
    for (int k = 0; k < repeats; ++k) {
      const double t0 = thread_seconds();
      for (long i = 0; i < reps; ++i) {
        q[0] += 1e-12;
        body();
      }
      top = std::min(top, (thread_seconds() - t0) / static_cast<double>(reps));
    }
    return top;
  };
  std::vector<std::pair<std::string, double>> out;
  out.emplace_back("aba_local", best([&] {
                     sink += pinocchio::aba(m.solve_model, m.solve_data, CRef(q), CRef(v), CRef(tau),
                                            pinocchio::Convention::LOCAL)[0];
                   }));
  out.emplace_back("aba_world", best([&] { sink += call_aba(m.solve_model, m.solve_data, q, v, tau)[0]; }));
  out.emplace_back("aba", std::min(out[0].second, out[1].second));  // the floor: the faster of the two
  out.emplace_back("rnea", best([&] { sink += call_rnea(m.model, m.data, q, v, a)[0]; }));
  out.emplace_back("crba", best([&] { sink += call_crba(m.model, m.data, q)(0, 0); }));
  out.emplace_back("nle", best([&] { sink += call_nle(m.model, m.data, q, v)[0]; }));
  out.emplace_back("crba_nle", best([&] {
                     sink += call_crba(m.model, m.data, q)(0, 0);
                     sink += call_nle(m.model, m.data, q, v)[0];
                   }));
  // μ from an M already formed: the eigenvalue part of measure_mu (R = I).
  const Mat I = Mat::Identity(n, n);
  const Form form(I, I, I, I, I, I, I, false, &I);
  Result calls;
  std::vector<double> mu(n);
  const double with_crba = best([&] {
    measure_mu(form, m.model, m.data, q, mu.data(), w, calls);
    sink += mu[0];
  });
  out.emplace_back("mu", with_crba);
  if (sink == 0.123456789) out.emplace_back("sink", sink);  // keeps the calls observable
  return out;
}

double Engine::bare_calls(const double* q_in, const double* v_in, long reps) {
  Impl& m = *impl_;
  const int n = m.model.nv;
  Vec q = Eigen::Map<const Vec>(q_in, n), v = Eigen::Map<const Vec>(v_in, n);
  double acc = 0.0;
  for (long r = 0; r < reps; ++r) {
    q[0] += 1e-9;
    pinocchio::crba(m.model, m.data, CRef(q));
    acc += m.data.M(0, 0) + call_nle(m.model, m.data, q, v)[0];
  }
  return acc;
}

}  // namespace pdtilc
