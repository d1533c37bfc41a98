// The Python binding of the trial engine (engine.hpp): pybind11 only, no Pinocchio header.
//
// Objects built once and handed to every trial: Kernel (the controller's model, and the plant
// of the digital mode), Form (the law's feedback form and what its ρ needs), Surface, Hardware.
// Every array argument is typed and shape-checked (a wrong one is a ValueError naming it), and
// the GIL is released while a trial runs. kernel.py is the only caller.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine.hpp"
#include "linearise.hpp"
#include "step.hpp"

namespace py = pybind11;
using pdtilc::Engine;
using pdtilc::Form;
using pdtilc::Hardware;
using pdtilc::Mat;
using pdtilc::Surface;
using pdtilc::Vec;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using IntArray = py::array_t<int, py::array::c_style | py::array::forcecast>;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

std::string shape_text(const std::vector<py::ssize_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += std::to_string(shape[i]) + (i + 1 < shape.size() ? ", " : "");
  return s + ")";
}

// A read-only view of a C-contiguous float64 array whose shape is checked against `shape`.
template <class A>
const typename A::value_type* checked(const A& a, std::vector<py::ssize_t> shape, const char* name) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = a.shape(i) == shape[i];
  if (!ok) {
    std::vector<py::ssize_t> got(a.shape(), a.shape() + a.ndim());
    throw std::invalid_argument(std::string("kernel argument ") + name + " must have shape " + shape_text(shape) +
                                ", got " + shape_text(got));
  }
  return a.data();
}

// The data of an optional array argument, checked against `shape` (None: null); `hold` keeps it alive.
const double* optional_rows(const py::object& obj, Array& hold, std::vector<py::ssize_t> shape, const char* name) {
  if (obj.is_none()) return nullptr;
  hold = obj.cast<Array>();
  return checked(hold, shape, name);
}

Mat matrix(const Array& a, py::ssize_t n, const char* name) {
  return Eigen::Map<const RowMat>(checked(a, {n, n}, name), n, n);
}

pdtilc::ModelSpec spec_of(const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
                          const Array& inertias, const Array& gravity) {
  pdtilc::ModelSpec s;
  s.njoints = parents.ndim() == 1 ? parents.shape(0) : -1;
  if (s.njoints < 1) throw std::invalid_argument("kernel argument parents must have shape (njoints,)");
  s.parents = parents.data();
  s.types = checked(types, {s.njoints}, "types");
  s.axes = checked(axes, {s.njoints, 3}, "axes");
  s.placements = checked(placements, {s.njoints, 12}, "placements");
  s.inertias = checked(inertias, {s.njoints, 10}, "inertias");
  s.gravity = checked(gravity, {3}, "gravity");
  return s;
}

std::unique_ptr<Engine> make_kernel(const IntArray& parents, const IntArray& types, const Array& axes,
                                    const Array& placements, const Array& inertias, const Array& gravity) {
  return std::make_unique<Engine>(spec_of(parents, types, axes, placements, inertias, gravity));
}

void set_plant(Engine& e, const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
               const Array& inertias, const Array& gravity) {
  e.set_plant(spec_of(parents, types, axes, placements, inertias, gravity));
}

void set_plant_friction(Engine& e, const Array& damping, const Array& friction, double width) {
  const py::ssize_t n = e.nv();
  e.set_plant_friction(Eigen::Map<const Vec>(checked(damping, {n}, "damping"), n),
                       Eigen::Map<const Vec>(checked(friction, {n}, "friction"), n), width);
}

Form make_form(const Array& Gs, const Array& Gr, const Array& Gp, const Array& Gd, const Array& K, const Array& Cp,
               const Array& Cd, bool model, const py::object& rho_root) {
  if (K.ndim() != 2) throw std::invalid_argument("kernel argument K must be an n×n matrix");
  const py::ssize_t n = K.shape(0);
  Mat root;
  if (!rho_root.is_none()) root = matrix(rho_root.cast<Array>(), n, "rho_root");
  return Form(matrix(Gs, n, "Gs"), matrix(Gr, n, "Gr"), matrix(Gp, n, "Gp"), matrix(Gd, n, "Gd"), matrix(K, n, "K"),
              matrix(Cp, n, "Cp"), matrix(Cd, n, "Cd"), model, rho_root.is_none() ? nullptr : &root);
}

Hardware make_hardware(int substeps, int sensor_delay, int actuator_delay, double encoder_step, bool filtered,
                       double beta, const Array& limit) {
  if (substeps < 1 || sensor_delay < 0 || actuator_delay < 0)
    throw std::invalid_argument("kernel arguments substeps must be >= 1 and the delays >= 0");
  if (limit.ndim() != 1) throw std::invalid_argument("kernel argument limit must have shape (n,)");
  Hardware hw;
  hw.substeps = substeps;
  hw.sensor_delay = sensor_delay;
  hw.actuator_delay = actuator_delay;
  hw.encoder_step = encoder_step;
  hw.filtered = filtered;
  hw.beta = beta;
  hw.limit = Eigen::Map<const Vec>(limit.data(), limit.shape(0));
  return hw;
}

// Zero-filled outputs: `count` arrays of rows × n, μ (rows × n, or rows × 0 when not measured), S0.
struct Buffers {
  std::vector<Array> arrays;
  Array mu, s0;
  pdtilc::Outputs out;
  Buffers(int count, py::ssize_t rows, py::ssize_t n, bool mu_rows) : mu({rows, mu_rows ? n : 0}), s0({n}) {
    for (int i = 0; i < count; ++i) {
      arrays.emplace_back(Array({rows, n}));
      double* p = arrays.back().mutable_data();
      std::fill(p, p + rows * n, 0.0);
      out.rows.push_back(p);
    }
    std::fill(mu.mutable_data(), mu.mutable_data() + rows * (mu_rows ? n : 0), 0.0);
    out.mu = mu.mutable_data();
    out.s0 = s0.mutable_data();
  }
  py::dict dict(const char* const* keys) const {
    py::dict d;
    for (size_t i = 0; i < arrays.size(); ++i) d[keys[i]] = arrays[i];
    d["mu"] = mu;
    d["s0"] = s0;
    return d;
  }
};

py::tuple result_tuple(const pdtilc::Result& r, py::dict arrays) {
  py::dict calls;
  calls["aba"] = r.aba;
  calls["rnea"] = r.rnea;
  calls["crba"] = r.crba;
  calls["nle"] = r.nle;
  calls["eig"] = r.eig;
  calls["seconds"] = r.seconds;
  calls["mu_seconds"] = r.mu_seconds;
  return py::make_tuple(r.status, r.fail_time, arrays, calls);
}

void check_form(const Engine& e, const Form& f) {
  if (f.n != e.nv())
    throw std::invalid_argument("kernel argument form has " + std::to_string(f.n) + " joints; the model has " +
                                std::to_string(e.nv()));
}

py::tuple run_ideal(Engine& e, const Form& f, const Surface& sf, const Array& qd, const Array& vd, const Array& ad,
                    const Array& decay, const Array& memory, const Array& disturbance, const Array& x0, double dt,
                    double bound) {
  check_form(e, f);
  const py::ssize_t n = e.nv();
  if (qd.ndim() != 2 || qd.shape(0) < 3 || qd.shape(0) % 2 != 1)
    throw std::invalid_argument("kernel argument qd must have 2·steps + 1 rows (steps >= 1), the half-step grid");
  const py::ssize_t half = qd.shape(0), rows = (half - 1) / 2 + 1;
  pdtilc::Inputs in;
  in.steps = static_cast<int>(rows - 1);
  in.dt = dt;
  in.bound = bound;
  in.qd = checked(qd, {half, n}, "qd");
  in.vd = checked(vd, {half, n}, "vd");
  in.ad = checked(ad, {half, n}, "ad");
  in.decay = checked(decay, {half}, "decay");
  in.memory = checked(memory, {half, n}, "memory");
  in.disturbance = checked(disturbance, {half, n}, "disturbance");
  in.x0 = checked(x0, {2 * n}, "x0");
  Buffers buf(8, rows, n, f.measure_mu);
  pdtilc::Result r;
  {
    py::gil_scoped_release release;
    r = e.run_ideal(f, sf, in, buf.out);
  }
  static const char* const keys[] = {"q", "v", "qdd", "u", "e", "edot", "s", "sdot"};
  return result_tuple(r, buf.dict(keys));
}

py::tuple run_digital(Engine& e, const Form& f, const Surface& sf, const Hardware& hw, const Array& qd,
                      const Array& vd, const Array& ad, const Array& decay, const Array& memory,
                      const Array& disturbance, const Array& noise_q, const Array& noise_v, const Array& x0,
                      double dt, double bound) {
  check_form(e, f);
  const py::ssize_t n = e.nv();
  if (hw.limit.size() != n) throw std::invalid_argument("kernel argument limit must have shape (" + std::to_string(n) + ")");
  if (qd.ndim() != 2 || qd.shape(0) < 2) throw std::invalid_argument("kernel argument qd must have steps + 1 rows (steps >= 1)");
  const py::ssize_t rows = qd.shape(0);
  const py::ssize_t stages = 2 * (rows - 1) * hw.substeps + 1;
  pdtilc::Inputs in;
  in.steps = static_cast<int>(rows - 1);
  in.dt = dt;
  in.bound = bound;
  in.qd = checked(qd, {rows, n}, "qd");
  in.vd = checked(vd, {rows, n}, "vd");
  in.ad = checked(ad, {rows, n}, "ad");
  in.decay = checked(decay, {rows}, "decay");
  in.memory = checked(memory, {rows, n}, "memory");
  in.disturbance = checked(disturbance, {stages, n}, "disturbance");
  in.noise_q = checked(noise_q, {rows, n}, "noise_q");
  in.noise_v = checked(noise_v, {rows, n}, "noise_v");
  in.x0 = checked(x0, {2 * n}, "x0");
  Buffers buf(11, rows, n, f.measure_mu);
  pdtilc::Result r;
  {
    py::gil_scoped_release release;
    r = e.run_digital(f, sf, hw, in, buf.out);
  }
  static const char* const keys[] = {"q", "v", "qdd", "u", "e", "edot", "s", "sdot", "q_true", "v_true", "torque"};
  return result_tuple(r, buf.dict(keys));
}

py::dict time_terms(Engine& e, const Array& q, const Array& v, long reps, int repeats) {
  const py::ssize_t n = e.nv();
  const double* qp = checked(q, {n}, "q");
  const double* vp = checked(v, {n}, "v");
  std::vector<std::pair<std::string, double>> terms;
  {
    py::gil_scoped_release release;
    terms = e.time_terms(qp, vp, reps, repeats);
  }
  py::dict d;
  for (const auto& t : terms) d[t.first.c_str()] = t.second;
  return d;
}

double bare_calls(Engine& e, const Array& q, const Array& v, long reps) {
  const py::ssize_t n = e.nv();
  const double* qp = checked(q, {n}, "q");
  const double* vp = checked(v, {n}, "v");
  py::gil_scoped_release release;
  return e.bare_calls(qp, vp, reps);
}


// -- the trial's linearisation (linearise.hpp; kernel.py linearise_digital / linearise_ideal / lifted_*) --------

std::unique_ptr<pdtilc::Lineariser> make_lineariser(const IntArray& parents, const IntArray& types, const Array& axes,
                                                    const Array& placements, const Array& inertias,
                                                    const Array& gravity) {
  return std::make_unique<pdtilc::Lineariser>(spec_of(parents, types, axes, placements, inertias, gravity));
}

py::tuple lin_digital(pdtilc::Lineariser& L, const Array& q, const Array& v, const Array& torque, const Array& Gp,
                      const Array& Gd, double period, int substeps, const py::object& dist) {
  const py::ssize_t n = L.nv();
  if (q.ndim() != 2 || q.shape(0) < 2) throw std::invalid_argument("kernel argument q must have N + 1 >= 2 rows");
  if (substeps < 1 || !(period > 0.0)) throw std::invalid_argument("kernel arguments period > 0, substeps >= 1");
  const py::ssize_t rows = q.shape(0), N = rows - 1;
  const double* qp = checked(q, {rows, n}, "q");
  const double* vp = checked(v, {rows, n}, "v");
  const double* tp = checked(torque, {rows, n}, "torque");
  const Mat gp = matrix(Gp, n, "Gp"), gd = matrix(Gd, n, "Gd");
  Array darr;
  const double* dp = optional_rows(dist, darr, {2 * N * substeps + 1, n}, "disturbance");
  Array A({N, 2 * n, 2 * n}), B({N, 2 * n, n});
  long bad;
  {
    py::gil_scoped_release release;
    bad = L.digital(static_cast<int>(N), qp, vp, tp, gp, gd, period, substeps, dp, A.mutable_data(), B.mutable_data());
  }
  return py::make_tuple(A, B, bad);
}

py::tuple lin_ideal(pdtilc::Lineariser& L, const Array& q, const Array& v, const Array& memory, const Array& qd,
                    const Array& vd, const Array& Gp, const Array& Gd, double dt, const py::object& dist) {
  const py::ssize_t n = L.nv();
  if (q.ndim() != 2 || q.shape(0) < 2) throw std::invalid_argument("kernel argument q must have N + 1 >= 2 rows");
  const py::ssize_t rows = q.shape(0), N = rows - 1, half = 2 * N + 1;
  const double* qp = checked(q, {rows, n}, "q");
  const double* vp = checked(v, {rows, n}, "v");
  const double* mp = checked(memory, {rows, n}, "memory");
  const double* qdp = checked(qd, {half, n}, "qd");
  const double* vdp = checked(vd, {half, n}, "vd");
  const Mat gp = matrix(Gp, n, "Gp"), gd = matrix(Gd, n, "Gd");
  Array darr;
  const double* dp = optional_rows(dist, darr, {half, n}, "disturbance");
  Array A({N, 2 * n, 2 * n}), B({N, 2 * n, n}), B1({N, 2 * n, n});
  long bad;
  {
    py::gil_scoped_release release;
    bad = L.ideal(static_cast<int>(N), qp, vp, mp, qdp, vdp, gp, gd, dt, dp, A.mutable_data(), B.mutable_data(),
                  B1.mutable_data());
  }
  return py::make_tuple(A, B, B1, bad);
}

// (J, nx, n) of a lifted system's A (J×nx×nx) and B (J×nx×n).
std::vector<py::ssize_t> lifted_dims(const Array& A, const Array& B) {
  if (A.ndim() != 3 || B.ndim() != 3 || A.shape(0) < 1 || A.shape(1) != A.shape(2) || B.shape(0) != A.shape(0) ||
      B.shape(1) != A.shape(1))
    throw std::invalid_argument("kernel arguments A (J, nx, nx) and B (J, nx, n), J >= 1, do not match");
  return {A.shape(0), A.shape(1), B.shape(2)};
}

Array lifted_forward(const Array& A, const Array& B, const Array& du, int outputs, int offset, py::ssize_t samples) {
  const auto d = lifted_dims(A, B);
  if (outputs < 1 || outputs > d[1] || offset < 0 || offset > 1 || d[0] + 1 - offset > samples)
    throw std::invalid_argument("kernel arguments outputs, offset, samples do not fit the lifted system");
  const double* up = checked(du, {samples, d[2]}, "du");
  Array y({samples, static_cast<py::ssize_t>(outputs)});
  std::fill(y.mutable_data(), y.mutable_data() + samples * outputs, 0.0);
  py::gil_scoped_release release;
  pdtilc::lifted_forward(static_cast<int>(d[0]), static_cast<int>(d[1]), static_cast<int>(d[2]), outputs, offset,
                         A.data(), B.data(), up, y.mutable_data());
  return y;
}

Array lifted_adjoint(const Array& A, const Array& B, const Array& lam, int outputs, int offset, py::ssize_t samples) {
  const auto d = lifted_dims(A, B);
  if (outputs < 1 || outputs > d[1] || offset < 0 || offset > 1 || d[0] + 1 - offset > samples)
    throw std::invalid_argument("kernel arguments outputs, offset, samples do not fit the lifted system");
  const double* lp = checked(lam, {samples, static_cast<py::ssize_t>(outputs)}, "lam");
  Array g({samples, d[2]});
  std::fill(g.mutable_data(), g.mutable_data() + samples * d[2], 0.0);
  py::gil_scoped_release release;
  pdtilc::lifted_adjoint(static_cast<int>(d[0]), static_cast<int>(d[1]), static_cast<int>(d[2]), outputs, offset,
                         A.data(), B.data(), lp, g.mutable_data());
  return g;
}

// norm-optimal Δu on a lifted system (linearise.hpp lifted_norm_optimal); (du, bad step or −1).
py::tuple lifted_norm_optimal(const Array& A, const Array& B, const Array& e, const Array& u, const Array& Q,
                              const Array& R, const Array& S, const Array& w, int outputs, int offset,
                              py::ssize_t samples) {
  const auto d = lifted_dims(A, B);
  if (outputs < 1 || outputs > d[1] || offset < 0 || offset > 1 || d[0] + 1 - offset > samples)
    throw std::invalid_argument("kernel arguments outputs, offset, samples do not fit the lifted system");
  const py::ssize_t p = outputs, n = d[2];
  const double* ep = checked(e, {samples, p}, "e");
  const double* up = checked(u, {samples, n}, "u");
  const double* qp = checked(Q, {p, p}, "Q");
  const double* rp = checked(R, {n, n}, "R");
  const double* sp = checked(S, {n, n}, "S");
  const double* wp = checked(w, {samples}, "w");
  Array du({samples, n});
  std::fill(du.mutable_data(), du.mutable_data() + samples * n, 0.0);
  long bad;
  {
    py::gil_scoped_release release;
    bad = pdtilc::lifted_norm_optimal(static_cast<int>(d[0]), static_cast<int>(d[1]), static_cast<int>(n), outputs,
                                      offset, A.data(), B.data(), ep, up, qp, rp, sp, wp, du.mutable_data());
  }
  return py::make_tuple(du, bad);
}

void register_linearise(py::module_& m) {
  py::class_<pdtilc::Lineariser>(m, "Lineariser", "The controller's model, and the linearisation of a finished trial")
      .def(py::init(&make_lineariser), py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
           py::arg("inertias"), py::arg("gravity"))
      .def_property_readonly("nv", &pdtilc::Lineariser::nv)
      .def_property_readonly("calls", &pdtilc::Lineariser::dABA_calls)
      .def("digital", &lin_digital, py::arg("q"), py::arg("v"), py::arg("torque"), py::arg("Gp"), py::arg("Gd"),
           py::arg("period"), py::arg("substeps"), py::arg("disturbance") = py::none())
      .def("ideal", &lin_ideal, py::arg("q"), py::arg("v"), py::arg("memory"), py::arg("qd"), py::arg("vd"),
           py::arg("Gp"), py::arg("Gd"), py::arg("dt"), py::arg("disturbance") = py::none());
  m.def("lifted_forward", &lifted_forward, py::arg("A"), py::arg("B"), py::arg("du"), py::arg("outputs"),
        py::arg("offset"), py::arg("samples"));
  m.def("lifted_norm_optimal", &lifted_norm_optimal, py::arg("A"), py::arg("B"), py::arg("e"), py::arg("u"),
        py::arg("Q"), py::arg("R"), py::arg("S"), py::arg("w"), py::arg("outputs"), py::arg("offset"),
        py::arg("samples"));
  m.def("lifted_adjoint", &lifted_adjoint, py::arg("A"), py::arg("B"), py::arg("lam"), py::arg("outputs"),
        py::arg("offset"), py::arg("samples"));
}

// -- end of the linearisation block ------------------------------------------------------------------------------
// ---- The controller's step (step.hpp): controller.py's engine="compiled", through kernel.py ----------
// A Step is built once per Controller; start() binds one trial's Python-owned arrays (kept alive here,
// written in place: the logs the Python step would fill); step() takes a float t and two contiguous
// float64 vectors without copying them, releases the GIL for the computation and returns a new command
// array, or None with `status` saying why (a t or a vector of another type: the adapter converts it and
// calls again; see pdtilc::StepStatus).

struct StepObject {
  pdtilc::Stepper stepper;
  py::ssize_t n;
  double dt;
  int status = 0;
  py::list keep;   // the bound trial's arrays (kept alive while the stepper points into them)
  py::list bound;  // the arrays of a start() in progress: they become `keep` once it has succeeded

  int samples_;

  StepObject(const pdtilc::ModelSpec& spec, const pdtilc::StepConfig& cfg)
      : stepper(spec, cfg), n(stepper.nv()), dt(cfg.dt), samples_(cfg.samples) {}

  // The data of a C-contiguous float64 vector of n entries, or null (no conversion, no copy).
  const double* vector_of(py::handle h) const {
    if (!py::array_t<double, py::array::c_style>::check_(h)) return nullptr;
    const auto a = py::reinterpret_borrow<py::array>(h);
    if (a.ndim() != 1 || a.shape(0) != n) return nullptr;
    return static_cast<const double*>(a.data());
  }

  double* rows_of(const py::handle& h, std::vector<py::ssize_t> shape, const char* name) {
    if (!py::array_t<double, py::array::c_style>::check_(h))
      throw std::invalid_argument(std::string("kernel argument ") + name + " must be a C-contiguous float64 array");
    auto a = py::reinterpret_borrow<py::array_t<double, py::array::c_style>>(h);
    checked(a, shape, name);
    bound.append(a);
    return a.mutable_data();
  }

  const double* input_of(const Array& a, std::vector<py::ssize_t> shape, const char* name) {
    const double* data = checked(a, shape, name);
    bound.append(a);
    return data;
  }

  void start(const Form& f, const Surface& sf, const Array& qd, const Array& vd, const Array& ad, const Array& decay,
             const Array& memory, const py::list& rows, const py::handle& step_times,
             const py::handle& s0, const py::object& previous) {
    // Unbind the last trial first: a start that fails below leaves the stepper stopped (its step()
    // refuses), never pointing into arrays that Python may free.
    stepper.stop();
    bound = py::list();
    if (f.n != n) throw std::invalid_argument("kernel argument form has another number of joints than the model");
    if (rows.size() != 8) throw std::invalid_argument("kernel argument rows must be the 8 logs of trial.SIGNALS");
    const py::ssize_t samples = qd.ndim() == 2 ? qd.shape(0) : 0;
    if (samples != static_cast<py::ssize_t>(samples_))
      throw std::invalid_argument("kernel argument qd must have the Step's number of samples");
    pdtilc::StepTrial tr;
    tr.qd = input_of(qd, {samples, n}, "qd");
    tr.vd = input_of(vd, {samples, n}, "vd");
    tr.ad = input_of(ad, {samples, n}, "ad");
    tr.decay = input_of(decay, {samples}, "decay");
    tr.memory = input_of(memory, {samples, n}, "memory");
    static const char* const names[] = {"q", "v", "qdd", "u", "e", "edot", "s", "sdot"};
    for (int k = 0; k < 8; ++k) tr.rows[k] = rows_of(rows[k], {samples, n}, names[k]);
    tr.step_times = rows_of(step_times, {samples}, "step_times");
    tr.s0 = rows_of(s0, {n}, "s0");
    std::vector<double> prev;
    if (!previous.is_none()) {
      const Array p = previous.cast<Array>();
      const double* d = checked(p, {n}, "previous");
      prev.assign(d, d + n);
      tr.previous = prev.data();
    }
    stepper.start(f, sf, tr);
    keep = bound;
    bound = py::list();
  }

  py::object step(const py::handle& t, const py::handle& q, const py::handle& v) {
    if ((status = stepper.ready())) return py::none();
    if (!PyFloat_Check(t.ptr())) {
      status = pdtilc::STEP_TIME_TYPE;
      return py::none();
    }
    const double tv = PyFloat_AS_DOUBLE(t.ptr());
    if (!(std::abs(tv - static_cast<double>(stepper.index()) * dt) <= 1e-6 * dt)) {
      status = pdtilc::STEP_TIME;
      return py::none();
    }
    const double* qp = vector_of(q);
    const double* vp = vector_of(v);
    if (qp == nullptr || vp == nullptr) {
      status = pdtilc::STEP_INPUT;
      return py::none();
    }
    Array out(n);
    double* o = out.mutable_data();
    {
      py::gil_scoped_release release;
      status = stepper.step(tv, qp, vp, o);
    }
    if (status != pdtilc::STEP_OK) return py::none();
    return std::move(out);
  }

  py::object hold(const py::handle& q, const py::handle& v) {
    const double* qp = vector_of(q);
    const double* vp = vector_of(v);
    if (qp == nullptr || vp == nullptr) {
      status = pdtilc::STEP_INPUT;
      return py::none();
    }
    status = pdtilc::STEP_OK;
    Array out(n);
    double* o = out.mutable_data();
    {
      py::gil_scoped_release release;
      stepper.hold(qp, vp, o);
    }
    return std::move(out);
  }

  Array last() const {
    Array out(n);
    std::copy(stepper.last(), stepper.last() + n, out.mutable_data());
    return out;
  }
};

std::unique_ptr<StepObject> make_step(const IntArray& parents, const IntArray& types, const Array& axes,
                                      const Array& placements, const Array& inertias, const Array& gravity,
                                      int samples, double dt, double beta, double deadline, bool filtered,
                                      bool position, bool timed, const Array& torque_limit,
                                      const Array& rate_limit, const Array& hold_damping) {
  if (samples < 1 || !(dt > 0.0)) throw std::invalid_argument("kernel arguments samples must be >= 1 and dt > 0");
  pdtilc::StepConfig c;
  c.samples = samples;
  c.dt = dt;
  c.beta = beta;
  c.deadline = deadline;
  c.filtered = filtered;
  c.position = position;
  c.timed = timed;
  const auto vec = [](const Array& a, const char* name) {
    if (a.ndim() != 1) throw std::invalid_argument(std::string("kernel argument ") + name + " must have shape (n,)");
    return Vec(Eigen::Map<const Vec>(a.data(), a.shape(0)));
  };
  c.torque_limit = vec(torque_limit, "torque_limit");
  c.rate_limit = vec(rate_limit, "rate_limit");
  c.hold_damping = vec(hold_damping, "hold_damping");
  return std::make_unique<StepObject>(spec_of(parents, types, axes, placements, inertias, gravity), c);
}

// Between trials: M(q_i)·x_i or RNEA(q_i, q̇_i, q̈_i) for every row (the laws' updates, through kernel.py).
Array rows_call(const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
                const Array& inertias, const Array& gravity, const Array& q, const Array& x, const py::object& a) {
  const pdtilc::ModelSpec spec = spec_of(parents, types, axes, placements, inertias, gravity);
  if (q.ndim() != 2) throw std::invalid_argument("kernel argument q must have shape (rows, n)");
  const py::ssize_t rows = q.shape(0), n = q.shape(1);
  const double* qp = checked(q, {rows, n}, "q");
  const double* xp = checked(x, {rows, n}, "x");
  Array acc;
  const double* ap = optional_rows(a, acc, {rows, n}, "a");
  Array out({rows, n});
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    if (ap == nullptr) pdtilc::mass_times(spec, rows, qp, xp, o);
    else pdtilc::inverse_dynamics(spec, rows, qp, xp, ap, o);
  }
  return out;
}

// μ_i = eig(M(q_i)⁻¹·R) for every row (a trial's ρ, the controller's finish_trial, through kernel.py).
Array mu_rows(const IntArray& parents, const IntArray& types, const Array& axes, const Array& placements,
              const Array& inertias, const Array& gravity, const Form& form, const Array& q) {
  const pdtilc::ModelSpec spec = spec_of(parents, types, axes, placements, inertias, gravity);
  if (q.ndim() != 2) throw std::invalid_argument("kernel argument q must have shape (rows, n)");
  const py::ssize_t rows = q.shape(0), n = q.shape(1);
  const double* qp = checked(q, {rows, n}, "q");
  Array out({rows, n});
  double* o = out.mutable_data();
  {
    py::gil_scoped_release release;
    pdtilc::mu_rows(spec, form, rows, qp, o);
  }
  return out;
}

void bind_step(py::module_& m) {
  m.def("mu_rows", &mu_rows, py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
        py::arg("inertias"), py::arg("gravity"), py::arg("form"), py::arg("q"),
        "mu = eig(M(q_i)^-1 R) per row, ascending (the form's rho_root L = R^(-1/2))");
  m.def("rows_call", &rows_call, py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
        py::arg("inertias"), py::arg("gravity"), py::arg("q"), py::arg("x"), py::arg("a") = py::none(),
        "a = None: M(q_i)·x_i per row; else RNEA(q_i, x_i, a_i) (x the velocities) per row");
  py::class_<StepObject>(m, "Step", "The controller's step (controller.py engine='compiled'), built once per Controller")
      .def(py::init(&make_step), py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
           py::arg("inertias"), py::arg("gravity"), py::arg("samples"), py::arg("dt"), py::arg("beta"),
           py::arg("deadline"), py::arg("filtered"), py::arg("position"), py::arg("timed"),
           py::arg("torque_limit"), py::arg("rate_limit"), py::arg("hold_damping"))
      .def("start", &StepObject::start, py::arg("form"), py::arg("surface"), py::arg("qd"), py::arg("vd"),
           py::arg("ad"), py::arg("decay"), py::arg("memory"), py::arg("rows"), py::arg("step_times"),
           py::arg("s0"), py::arg("previous"))
      .def("stop", [](StepObject& s) { s.stepper.stop(); })
      .def("step", &StepObject::step, py::arg("t"), py::arg("q"), py::arg("v"))
      .def("hold", &StepObject::hold, py::arg("q"), py::arg("v"))
      .def("last", &StepObject::last)
      .def_readonly("status", &StepObject::status)
      .def_property_readonly("index", [](const StepObject& s) { return s.stepper.index(); })
      .def_property_readonly("elapsed", [](const StepObject& s) { return s.stepper.elapsed(); });
}
// ---- end of the controller's step ----------------------------------------------------------------

}  // namespace

PYBIND11_MODULE(_trial_kernel, m) {
  m.doc() = "pdtilc_pin's compiled trial kernel (RK4 over Pinocchio's C++ API; kernel.py is its adapter)";
  m.attr("API") = 2;  // kernel.py refuses a kernel built from another interface
  py::class_<Form>(m, "Form", "A law's feedback form and what its ρ needs, built once per law")
      .def(py::init(&make_form), py::arg("Gs"), py::arg("Gr"), py::arg("Gp"), py::arg("Gd"), py::arg("K"),
           py::arg("Cp"), py::arg("Cd"), py::arg("model"), py::arg("rho_root") = py::none())
      .def_readonly("n", &Form::n)
      .def_readonly("model", &Form::model)
      .def_readonly("measure_mu", &Form::measure_mu);
  py::class_<Surface>(m, "Surface", "The predefined-time surface's constants")
      .def(py::init<double, double, double, double, double, double>(), py::arg("c"), py::arg("a"), py::arg("b"),
           py::arg("lam"), py::arg("alpha"), py::arg("eps"));
  py::class_<Hardware>(m, "Hardware", "The digital mode's sensors, actuators and plant substeps")
      .def(py::init(&make_hardware), py::arg("substeps"), py::arg("sensor_delay"), py::arg("actuator_delay"),
           py::arg("encoder_step"), py::arg("filtered"), py::arg("beta"), py::arg("limit"));
  py::class_<Engine>(m, "Kernel", "One model (and a plant), and the two trial loops")
      .def(py::init(&make_kernel), py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
           py::arg("inertias"), py::arg("gravity"))
      .def_property_readonly("nv", &Engine::nv)
      .def("set_plant_friction", &set_plant_friction, py::arg("damping"), py::arg("friction"), py::arg("width"))
      .def("set_plant", &set_plant, py::arg("parents"), py::arg("types"), py::arg("axes"), py::arg("placements"),
           py::arg("inertias"), py::arg("gravity"))
      .def("run_ideal", &run_ideal, py::arg("form"), py::arg("surface"), py::arg("qd"), py::arg("vd"), py::arg("ad"),
           py::arg("decay"), py::arg("memory"), py::arg("disturbance"), py::arg("x0"), py::arg("dt"),
           py::arg("bound"))
      .def("run_digital", &run_digital, py::arg("form"), py::arg("surface"), py::arg("hardware"), py::arg("qd"),
           py::arg("vd"), py::arg("ad"), py::arg("decay"), py::arg("memory"), py::arg("disturbance"),
           py::arg("noise_q"), py::arg("noise_v"), py::arg("x0"), py::arg("dt"), py::arg("bound"))
      .def("time_terms", &time_terms, py::arg("q"), py::arg("v"), py::arg("reps"), py::arg("repeats") = 5)
      .def("bare_calls", &bare_calls, py::arg("q"), py::arg("v"), py::arg("reps"));
  register_linearise(m);
  bind_step(m);  // the controller's step (its block above)
}
