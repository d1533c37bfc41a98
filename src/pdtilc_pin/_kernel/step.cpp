// The controller's step over Pinocchio (step.hpp): controller.py Controller.step in C++, with the
// signals and the law's feedback of the digital trial loop (loop.hpp, shared with engine.cpp).
//
// At step i (t = i·Tc) from measured q, q̇:
//   e = q − q_d,i,  ė = q̇ − q̇_d,i,  S0 = ė(0) + φ(e(0)) at i = 0
//   â = 0 at i = 0, else (q̇_i − q̇_(i−1))/Tc, or â_(i−1) + β·((q̇_i − q̇_(i−1))/Tc − â_(i−1)) (filtered)
//   S, R (loop.hpp signals);  u = u0 + K·â (loop.hpp feedback), or q_cmd = q_d,i + m_i (position)
//   u ← clip(u, u_prev ± rate·Tc), then clip(u, ±limit)                       (torque interface)
// and the row i of every log (q, q̇, â, u, e, ė, S, R + â); ρ's μ is formed between trials (mu_rows).
// Every buffer is sized at construction or bound at start: a step allocates nothing.

#include "step.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>

#include "loop.hpp"

namespace pdtilc {

namespace {

double monotonic_seconds() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

}  // namespace

struct Stepper::Impl {
  Model model;
  Data data;
  StepConfig cfg;
  std::unique_ptr<Form> form;
  Surface surface;
  StepTrial trial;
  Work w;
  Result calls;
  Vec q, v, a, v_prev, s0, u, u_prev, q_hold, g;
  bool started = false, have_prev = false, have_hold = false;
  long i = 0;
  double elapsed = 0.0;

  Impl(const ModelSpec& s, const StepConfig& c)
      : model(build_model(s)), data(model), cfg(c), w(model.nv) {
    const int n = model.nv;
    for (Vec* x : {&q, &v, &a, &v_prev, &s0, &u, &u_prev, &q_hold, &g}) x->setZero(n);
  }

  // sat(u): within rate·Tc of the previous command, then within ±limit (controller.py _limited).
  void limit(Vec& x) const {
    if (cfg.position) return;
    const int n = model.nv;
    if (have_prev) {
      for (int j = 0; j < n; ++j) {
        const double du = cfg.rate_limit[j] * cfg.dt;
        x[j] = std::min(std::max(x[j], u_prev[j] - du), u_prev[j] + du);
      }
    }
    for (int j = 0; j < n; ++j) x[j] = std::min(std::max(x[j], -cfg.torque_limit[j]), cfg.torque_limit[j]);
  }
};

Stepper::Stepper(const ModelSpec& model, const StepConfig& config) : impl_(std::make_unique<Impl>(model, config)) {
  const long n = impl_->model.nv;
  if (config.torque_limit.size() != n || config.rate_limit.size() != n || config.hold_damping.size() != n)
    throw std::invalid_argument("the step's limits and hold damping must have one entry per joint");
}
Stepper::~Stepper() = default;

int Stepper::nv() const { return impl_->model.nv; }
int Stepper::ready() const {
  if (!impl_->started) return STEP_NOT_STARTED;
  return impl_->i >= impl_->cfg.samples ? STEP_OVER : STEP_OK;
}
long Stepper::index() const { return impl_->i; }
double Stepper::elapsed() const { return impl_->elapsed; }
const double* Stepper::last() const { return impl_->u.data(); }

void Stepper::start(const Form& form, const Surface& surface, const StepTrial& trial) {
  Impl& m = *impl_;
  if (form.n != m.model.nv) throw std::invalid_argument("the law's form has another number of joints than the model");
  m.form = std::make_unique<Form>(form);
  m.surface = surface;
  m.trial = trial;
  m.i = 0;
  m.s0.setZero();
  m.v_prev.setZero();
  m.a.setZero();
  m.have_hold = false;
  m.have_prev = trial.previous != nullptr;
  if (m.have_prev) m.u_prev = Eigen::Map<const Vec>(trial.previous, m.model.nv);
  m.trial.previous = nullptr;
  m.started = true;
}

void Stepper::stop() { impl_->started = false; }

int Stepper::step(double t, const double* q_in, const double* v_in, double* out) {
  Impl& m = *impl_;
  const double t0 = m.cfg.timed ? monotonic_seconds() : 0.0;
  if (const int st = ready()) return st;
  const long i = m.i;
  const double dt = m.cfg.dt;
  if (!(std::abs(t - static_cast<double>(i) * dt) <= 1e-6 * dt)) return STEP_TIME;
  const int n = m.model.nv;
  const Form& f = *m.form;
  const StepTrial& tr = m.trial;
  const long row = i * n;
  const double *qd = tr.qd + row, *vd = tr.vd + row, *ad = tr.ad + row;
  Work& w = m.w;
  for (int j = 0; j < n; ++j) {
    m.q[j] = q_in[j];
    m.v[j] = v_in[j];
  }
  // â, and S0 at the first sample (kept even when the command turns out non-finite, as in Python).
  Vec& a = m.a;
  if (i == 0) {
    for (int j = 0; j < n; ++j) {
      double phi0, dphi0;
      m.surface.phi(m.q[j] - qd[j], phi0, dphi0);
      m.s0[j] = (m.v[j] - vd[j]) + phi0;
      tr.s0[j] = m.s0[j];
    }
    a.setZero();
  } else {
    for (int j = 0; j < n; ++j) {
      const double raw = (m.v[j] - m.v_prev[j]) / dt;
      a[j] = m.cfg.filtered ? a[j] + m.cfg.beta * (raw - a[j]) : raw;
    }
  }
  m.v_prev = m.v;
  signals(m.surface, true, qd, vd, ad, tr.decay[i], m.s0, m.q, m.v, w);
  Vec& u = m.u;
  if (m.cfg.position) {
    for (int j = 0; j < n; ++j) u[j] = qd[j] + tr.memory[row + j];
  } else {
    feedback(f, tr.memory + row, ad, m.model, m.data, m.q, m.v, w, m.calls);
    u = w.u0;
    f.K.add(u, a);
  }
  if (!u.allFinite()) return STEP_NONFINITE;
  m.limit(u);
  // The step is taken: its logs.
  m.u_prev = u;
  m.have_prev = true;
  for (int j = 0; j < n; ++j) {
    tr.rows[0][row + j] = m.q[j];
    tr.rows[1][row + j] = m.v[j];
    tr.rows[2][row + j] = a[j];
    tr.rows[3][row + j] = u[j];
    tr.rows[4][row + j] = w.e[j];
    tr.rows[5][row + j] = w.ed[j];
    tr.rows[6][row + j] = w.s[j];
    tr.rows[7][row + j] = w.rest[j] + a[j];
  }
  m.i = i + 1;
  std::memcpy(out, m.u.data(), sizeof(double) * n);
  if (m.cfg.timed) {
    m.elapsed = monotonic_seconds() - t0;
    tr.step_times[i] = m.elapsed;
    if (m.elapsed > m.cfg.deadline) return STEP_OVERRUN;
  }
  return STEP_OK;
}

void Stepper::hold(const double* q_in, const double* v_in, double* out) {
  Impl& m = *impl_;
  const int n = m.model.nv;
  for (int j = 0; j < n; ++j) {
    m.q[j] = q_in[j];
    m.v[j] = v_in[j];
  }
  if (m.cfg.position) {
    if (!m.have_hold) {
      m.q_hold = m.q;
      m.have_hold = true;
    }
    std::memcpy(out, m.q_hold.data(), sizeof(double) * n);
    return;
  }
  m.g = pinocchio::computeGeneralizedGravity(m.model, m.data, CRef(m.q));
  for (int j = 0; j < n; ++j) m.w.rhs[j] = m.g[j] - m.cfg.hold_damping[j] * m.v[j];
  m.limit(m.w.rhs);
  m.u_prev = m.w.rhs;
  m.have_prev = true;
  std::memcpy(out, m.w.rhs.data(), sizeof(double) * n);
}

void mass_times(const ModelSpec& spec, long rows, const double* q, const double* x, double* out) {
  const Model model = build_model(spec);
  Data data(model);
  const int n = model.nv;
  Vec qi(n);
  for (long i = 0; i < rows; ++i) {
    qi = Eigen::Map<const Vec>(q + i * n, n);
    const Mat& M = call_crba(model, data, qi);
    Eigen::Map<Vec>(out + i * n, n).noalias() = M * Eigen::Map<const Vec>(x + i * n, n);
  }
}

void inverse_dynamics(const ModelSpec& spec, long rows, const double* q, const double* v, const double* a,
                      double* out) {
  const Model model = build_model(spec);
  Data data(model);
  const int n = model.nv;
  Vec qi(n), vi(n), ai(n);
  for (long i = 0; i < rows; ++i) {
    qi = Eigen::Map<const Vec>(q + i * n, n);
    vi = Eigen::Map<const Vec>(v + i * n, n);
    ai = Eigen::Map<const Vec>(a + i * n, n);
    Eigen::Map<Vec>(out + i * n, n) = call_rnea(model, data, qi, vi, ai);
  }
}

void mu_rows(const ModelSpec& spec, const Form& form, long rows, const double* q, double* out) {
  const Model model = build_model(spec);
  Data data(model);
  const int n = model.nv;
  if (!form.measure_mu || form.n != n) throw std::invalid_argument("mu_rows needs a form of the model that measures mu");
  Work w(n);
  Result calls;
  Vec qi(n);
  for (long i = 0; i < rows; ++i) {
    qi = Eigen::Map<const Vec>(q + i * n, n);
    eigen_mu(form, model, data, qi, out + i * n, w, calls);
  }
}

}  // namespace pdtilc
