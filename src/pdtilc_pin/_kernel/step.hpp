// The controller's step in C++ (controller.py Controller.step, engine="compiled"): one object per
// Controller, built once, that a trial binds to the Python-owned arrays (reference samples, memory,
// the trial's logs) and then steps one control period at a time. Plain Eigen and C++ types only (no
// Pinocchio, no pybind11), as engine.hpp: step.cpp implements it over Pinocchio, bindings.cpp binds it.
#pragma once

#include <Eigen/Core>

#include <memory>

#include "engine.hpp"

namespace pdtilc {

// What a step reports besides its command (kernel.py STEP_STATUS names them; 0: the command is ready).
enum StepStatus {
  STEP_OK = 0,
  STEP_NOT_STARTED = 1,  // no trial bound (start_trial not called, or the trial finished / aborted)
  STEP_OVER = 2,         // every sample of the trial was taken
  STEP_TIME_TYPE = 3,    // t is not a Python float (the adapter converts it and calls again)
  STEP_TIME = 4,         // t ≠ i·Tc
  STEP_INPUT = 5,        // q or q̇ not n contiguous float64 (the adapter converts it and calls again)
  STEP_NONFINITE = 6,    // the command turned non-finite (nothing logged, the step not taken)
  STEP_OVERRUN = 7,      // the step was taken and logged, and its own time exceeded the deadline
};

// The controller's constants (Controller.__init__).
struct StepConfig {
  int samples = 0;
  double dt = 0.0, beta = 1.0, deadline = 0.0;
  bool filtered = false;  // acceleration = "filtered"
  bool position = false;  // the position interface: q_cmd = q_d + m (laws/position.py), no limits, no K
  bool timed = true;      // measure the step's own time (CLOCK_MONOTONIC, time.perf_counter's clock)
  Vec torque_limit, rate_limit, hold_damping;  // per joint (inf: none)
};

// One trial's Python-owned arrays (row-major, C-contiguous), kept alive by the binding.
struct StepTrial {
  const double *qd = nullptr, *vd = nullptr, *ad = nullptr, *decay = nullptr, *memory = nullptr;
  double* rows[8] = {};  // q v qdd u e edot s sdot (trial.SIGNALS), samples × n each
  double* step_times = nullptr;  // samples [s]
  double* s0 = nullptr;          // n
  const double* previous = nullptr;  // the torque held at t = 0 (rate limit from it), or null
};

class Stepper {
 public:
  Stepper(const ModelSpec& model, const StepConfig& config);
  ~Stepper();
  Stepper(const Stepper&) = delete;
  Stepper& operator=(const Stepper&) = delete;

  int nv() const;
  // STEP_NOT_STARTED or STEP_OVER when no step can be taken now, else STEP_OK.
  int ready() const;
  // Bind a trial (the law's form of this trial, the surface) and reset the step's state.
  void start(const Form& form, const Surface& surface, const StepTrial& trial);
  // No trial bound any more (finish_trial, abort_trial).
  void stop();
  // One step at t from measured q, q̇ (n each) into out (n); returns a StepStatus. Allocates nothing.
  int step(double t, const double* q, const double* v, double* out);
  // The hold command (controller.py Controller._hold) into out; allocates nothing.
  void hold(const double* q, const double* v, double* out);

  long index() const;     // steps taken in this trial
  double elapsed() const;  // the last step's own time [s]
  const double* last() const;  // the last command (n)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Between trials, row by row over `rows` samples (row-major rows × n arrays): out_i = M(q_i)·x_i (M with
// both triangles, as the laws symmetrise crba's) or out_i = RNEA(q_i, q̇_i, q̈_i), on the model `spec`.
void mass_times(const ModelSpec& spec, long rows, const double* q, const double* x, double* out);
void inverse_dynamics(const ModelSpec& spec, long rows, const double* q, const double* v, const double* a,
                      double* out);
// μ_i = eig(M(q_i)⁻¹·R) (n values per row, ascending) for a form that measures μ (the trial engines' own).
void mu_rows(const ModelSpec& spec, const Form& form, long rows, const double* q, double* out);

}  // namespace pdtilc
