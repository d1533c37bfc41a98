// The linearisation of a finished trial's sampled closed loop (the C++ twin of pdtilc_pin/linearise.py)
// and the lifted system's forward and adjoint passes: plain Eigen and C++ types, no Pinocchio and no
// pybind11 (linearise.cpp holds the Pinocchio side, bindings.cpp the Python one).
#pragma once

#include <Eigen/Core>

#include <memory>

#include "engine.hpp"

namespace pdtilc {

// δx_{i+1} = A_i·δx_i + B_i·δu_i (+ B1_i·δu_{i+1}) along the trial's samples, from ∂ABA at every RK4 stage.
// Arrays are row-major: q, v, inputs (N+1)×n; A N×2n×2n; B, B1 N×2n×n. Each call returns −1, or the
// first sample i whose A_i, B_i (B1_i) are not finite (the arrays are then partly written).
class Lineariser {
 public:
  explicit Lineariser(const ModelSpec& model);
  ~Lineariser();
  Lineariser(const Lineariser&) = delete;
  Lineariser& operator=(const Lineariser&) = delete;

  int nv() const;
  long dABA_calls() const { return calls_; }

  // The digital mode: τ_i (torque) held over the period, `substeps` RK4 steps of period/substeps,
  // the feedback Gp·e + Gd·ė on the sampled state; dist: d at the stage times (2·N·substeps + 1 rows) or null.
  long digital(int N, const double* q, const double* v, const double* torque, const Mat& Gp, const Mat& Gd,
               double period, int substeps, const double* dist, double* A, double* B);
  // The ideal mode: one RK4 step of dt, memory interpolated linearly, the feedback at every stage;
  // qd, vd (and dist or null) on the half-step grid (2N + 1 rows).
  long ideal(int N, const double* q, const double* v, const double* memory, const double* qd, const double* vd,
             const Mat& Gp, const Mat& Gd, double dt, const double* dist, double* A, double* B, double* B1);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  long calls_ = 0;
};

// The lifted LTV system in standard form (linearise.py LiftedSystem): J steps, state nx, input n,
// output p = the first p states, y row s(j) = j + 1 − offset. A: J×nx×nx, B: J×nx×n (row-major).
// forward: y = G·du (samples × p, zero first); adjoint: g = Gᵀ·λ (samples × n, zero first).
void lifted_forward(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* du,
                    double* y);
void lifted_adjoint(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* lam,
                    double* g);
// norm-optimal: du = argmin Σ ‖e + G·du‖²_Q + ‖du‖²_R + ‖u + du‖²_S by the backward Riccati sweep and the
// forward pass of linearise.py LiftedSystem.norm_optimal (the same algebra, in the same order). e: samples × p,
// u: samples × n, Q: p×p, R, S: n×n, w: samples (row-major); du: samples × n, zero first (rows ≥ J stay 0).
// Returns −1, or the first step j whose Riccati solve was singular or non-finite.
long lifted_norm_optimal(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* e,
                         const double* u, const double* Q, const double* R, const double* S, const double* w,
                         double* du);

}  // namespace pdtilc
