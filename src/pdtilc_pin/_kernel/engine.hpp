// The trial engine's interface: plain Eigen and C++ types only, no Pinocchio and no pybind11,
// so that the two translation units (engine.cpp over Pinocchio, bindings.cpp over pybind11)
// compile separately (each in a fraction of the memory and time of one unit holding both).
#pragma once

#include <Eigen/Core>

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "surface.hpp"

namespace pdtilc {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;

// A model described joint by joint (index 0 is the universe): the arrays of kernel.py model_arrays.
struct ModelSpec {
  long njoints = 0;
  const int* parents = nullptr;     // njoints
  const int* types = nullptr;       // njoints, codes of kernel.py _JOINT_CODES
  const double* axes = nullptr;     // njoints × 3
  const double* placements = nullptr;  // njoints × 12: rotation (row-major), translation
  const double* inertias = nullptr;    // njoints × 10: mass, lever, Ixx Ixy Iyy Ixz Iyz Izz
  const double* gravity = nullptr;     // 3
};

// One n×n gain of the form: unused (zero), diagonal (kept as its diagonal) or full.
struct Gain {
  bool used = false, diagonal = true;
  Vec diag;
  Mat full;

  Gain() = default;
  explicit Gain(const Mat& m);
  // out += G·x
  void add(Vec& out, const Vec& x) const {
    if (!used) return;
    if (diagonal) out.array() += diag.array() * x.array();
    else out.noalias() += full * x;
  }
};

// The law's generic feedback form (laws/base.py FeedbackForm), built once per law:
//   u = m + Gs·S + Gr·R + Gp·e + Gd·ė [+ M(q)·(q̈_d + Cp·e + Cd·ė) + h(q, q̇)] + K·q̈
// and what the law's ρ needs: L = R^(−1/2) when ρ is a function of μ = eig(M⁻¹·R), else nothing
// (then the trial never forms M(q) for ρ).
struct Form {
  int n = 0;
  Gain Gs, Gr, Gp, Gd, K, Cp, Cd;
  Mat Kfull;                 // K as given (the full-K route: (M − K)·q̈ = u0 + d − h by LU)
  bool model = false;        // the bracket: one RNEA per evaluation
  bool measure_mu = false;   // μ at every sample (crba + eigenvalues)
  bool diag_root = true;     // L diagonal: L·M·L by scaling
  Mat root;                  // L
  Vec root_diag;             // its diagonal

  Form(const Mat& Gs, const Mat& Gr, const Mat& Gp, const Mat& Gd, const Mat& K, const Mat& Cp, const Mat& Cd,
       bool model, const Mat* rho_root);
  bool uses_surface() const { return Gs.used || Gr.used; }
};

// The digital mode's hardware (DigitalSettings and the Controller's derived values).
struct Hardware {
  int substeps = 1, sensor_delay = 0, actuator_delay = 0;
  double encoder_step = 0.0;  // 2π/counts [rad], 0: no quantisation
  bool filtered = false;      // q̈ estimate low-passed with factor beta
  double beta = 1.0;
  Vec limit;                  // |u| bound per joint [N·m]
};

// The trial's inputs, row-major arrays on the engine's grid (see Engine::run_ideal / run_digital).
struct Inputs {
  int steps = 0;
  double dt = 0.0, bound = 0.0;
  const double *qd = nullptr, *vd = nullptr, *ad = nullptr, *decay = nullptr, *memory = nullptr;
  const double* disturbance = nullptr;
  const double *noise_q = nullptr, *noise_v = nullptr;  // digital only
  const double* x0 = nullptr;
};

// Where the trial writes: rows of n per sample. Ideal: q v qdd u e edot s sdot;
// digital: the same (as the controller saw them), then q_true v_true torque.
struct Outputs {
  std::vector<double*> rows;
  double* mu = nullptr;  // (steps + 1) × n when the form measures μ
  double* s0 = nullptr;  // n
};

// What a trial did: its status (0 done, 1 diverged, 2 M − K singular, 3 non-finite torque),
// when it stopped, and how many calls of each Pinocchio algorithm it made.
struct Result {
  int status = 0;
  double fail_time = 0.0;
  long aba = 0, rnea = 0, crba = 0, nle = 0, eig = 0;
  double seconds = 0.0;     // the loop's own CPU time (its thread's)
  double mu_seconds = 0.0;  // of which forming M and μ at the samples (wall clock, summed per sample)
};

class Engine {
 public:
  explicit Engine(const ModelSpec& model);
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  int nv() const;
  // The plant of the digital mode (default: the controller's model itself).
  void set_plant(const ModelSpec& plant);
  // The plant's joint friction f_p(q̇) = damping∘q̇ + friction∘tanh(q̇/width) [N·m] (zeros: none).
  void set_plant_friction(const Vec& damping, const Vec& friction, double width);

  // The ideal mode: RK4 on the model with the law's exact algebraic loop; inputs on the
  // half-step grid (2·steps + 1 rows), outputs on the samples (steps + 1 rows).
  Result run_ideal(const Form& form, const Surface& surface, const Inputs& in, const Outputs& out);
  // The digital mode: the controller every period dt on the model, the plant integrated with
  // `substeps` RK4 steps under the held torque; inputs on the samples, the disturbance on the
  // plant's stage grid (2·steps·substeps + 1 rows).
  Result run_digital(const Form& form, const Surface& surface, const Hardware& hw, const Inputs& in,
                     const Outputs& out);

  // CPU seconds per call of each algorithm a stage may need, best of `repeats` runs of `reps` calls,
  // at (q, v): aba_local, aba_world, aba (the faster: the floor), rnea, crba, nle, crba_nle, mu (crba + μ).
  std::vector<std::pair<std::string, double>> time_terms(const double* q, const double* v, long reps,
                                                          int repeats);
  // `reps` calls of crba + nonLinearEffects (the self-check and the benchmarks' reference).
  double bare_calls(const double* q, const double* v, long reps);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace pdtilc
