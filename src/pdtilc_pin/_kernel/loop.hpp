// The parts of a law's evaluation that every compiled loop shares (engine.cpp's two trial loops and
// step.cpp's controller step): the Pinocchio calls through the library's instantiations, the model
// rebuilt from its joint-by-joint description, the per-evaluation work vectors, the signals
// e, ė, S, R and the generic feedback u0 (laws/base.py FeedbackForm.evaluate). An internal header
// over Pinocchio: included by those units only (bindings.cpp stays free of Pinocchio).
#pragma once

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <stdexcept>
#include <string>

#include "engine.hpp"
#include "model.hpp"

namespace pdtilc {
namespace {

using pinocchio::Data;
using pinocchio::Inertia;
using pinocchio::Model;
using pinocchio::SE3;
using CRef = Eigen::Ref<const Vec>;

// Joint type codes shared with kernel.py.
enum JointCode { RX = 0, RY = 1, RZ = 2, RU = 3, PX = 4, PY = 5, PZ = 6, PU = 7 };

// The library's instantiations (no template of Pinocchio's algorithms is compiled here).
// ABA in the world convention: the same q̈ as the local one (to 1e-14, pin.aba's default, which the
// numpy engine calls) and measured 1–15 % faster on the shipped arms (time_terms: aba, aba_world).
const Vec& call_aba(const Model& m, Data& d, const CRef& q, const CRef& v, const CRef& tau) {
  return pinocchio::aba(m, d, q, v, tau, pinocchio::Convention::WORLD);
}
const Vec& call_rnea(const Model& m, Data& d, const CRef& q, const CRef& v, const CRef& a) {
  return pinocchio::rnea(m, d, q, v, a);
}
const Vec& call_nle(const Model& m, Data& d, const CRef& q, const CRef& v) {
  return pinocchio::nonLinearEffects(m, d, q, v);
}
// M(q), both triangles (crba fills the upper one).
const Mat& call_crba(const Model& m, Data& d, const CRef& q) {
  pinocchio::crba(m, d, q);
  d.M.triangularView<Eigen::StrictlyLower>() = d.M.transpose();
  return d.M;
}

// The per-evaluation vectors of the law (sized once per trial: no allocation in the loop).
struct Work {
  Vec e, ed, s, rest, u0, aref, rhs, qdd, sym_diag;
  Mat sym;
  Eigen::SelfAdjointEigenSolver<Mat> eig;
  Eigen::PartialPivLU<Mat> lu;
  explicit Work(int n)
      : e(Vec::Zero(n)), ed(Vec::Zero(n)), s(Vec::Zero(n)), rest(Vec::Zero(n)), u0(Vec::Zero(n)),
        aref(Vec::Zero(n)), rhs(Vec::Zero(n)), qdd(Vec::Zero(n)), sym_diag(Vec::Zero(n)), sym(n, n), eig(n), lu(n) {}
};

// e, ė, and, when `with_surface`, S and R at one instant (reference row qd, vd, ad; decay = exp(−α·t)).
inline void signals(const Surface& sf, bool with_surface, const double* qd, const double* vd, const double* ad,
                    double decay, const Vec& s0, const Vec& q, const Vec& v, Work& w) {
  const Eigen::Index n = q.size();
  for (Eigen::Index i = 0; i < n; ++i) {
    w.e[i] = q[i] - qd[i];
    w.ed[i] = v[i] - vd[i];
  }
  if (!with_surface) return;
  for (Eigen::Index i = 0; i < n; ++i) {
    double phi, dphi;
    sf.phi(w.e[i], phi, dphi);
    const double wi = s0[i] * decay;
    w.s[i] = w.ed[i] + phi - wi;
    w.rest[i] = -ad[i] + dphi * w.ed[i] + sf.alpha * wi;
  }
}

// u0 = m + Gs·S + Gr·R + Gp·e + Gd·ė [+ RNEA(q, q̇, q̈_d + Cp·e + Cd·ė)] (laws/base.py FeedbackForm.evaluate).
inline void feedback(const Form& f, const double* memory, const double* ad, const Model& model, Data& data,
                     const Vec& q, const Vec& v, Work& w, Result& calls) {
  w.u0 = Eigen::Map<const Vec>(memory, f.n);
  f.Gs.add(w.u0, w.s);
  f.Gr.add(w.u0, w.rest);
  f.Gp.add(w.u0, w.e);
  f.Gd.add(w.u0, w.ed);
  if (f.model) {
    w.aref = Eigen::Map<const Vec>(ad, f.n);
    f.Cp.add(w.aref, w.e);
    f.Cd.add(w.aref, w.ed);
    w.u0 += call_rnea(model, data, q, v, w.aref);
    ++calls.rnea;
  }
}

// μ = eig(M⁻¹·R) at q into mu (n values, ascending), as 1/eig(L·M·L), L = R^(−1/2) (Form::root).
inline void eigen_mu(const Form& f, const Model& model, Data& data, const Vec& q, double* mu, Work& w,
                     Result& calls) {
  const Mat& M = call_crba(model, data, q);
  ++calls.crba;
  const int n = f.n;
  if (f.diag_root) {
    const Vec& l = f.root_diag;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) w.sym(i, j) = l[i] * M(i, j) * l[j];
  } else {
    w.sym.noalias() = f.root * M * f.root;
  }
  if (n == 2) {
    // Closed form: the larger root without cancellation, the smaller one as det / larger.
    const double a = w.sym(0, 0), b = 0.5 * (w.sym(0, 1) + w.sym(1, 0)), c = w.sym(1, 1);
    const double hi = 0.5 * (a + c) + std::hypot(0.5 * (a - c), b);
    const double lo = (a * c - b * b) / hi;
    mu[0] = 1.0 / hi;
    mu[1] = 1.0 / lo;
    return;
  }
  w.eig.compute(w.sym, Eigen::EigenvaluesOnly);
  ++calls.eig;
  for (int i = 0; i < n; ++i) mu[i] = 1.0 / w.eig.eigenvalues()[n - 1 - i];
}

}  // namespace
}  // namespace pdtilc
