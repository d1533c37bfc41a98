// The predefined-time surface's φ and φ' for the compiled kernel: the C++ twin of
// pdtilc_pin/surface.py (PredefinedTimeSurface.phi_dphi), pinned to it by the engine tests.
#pragma once

#include <algorithm>
#include <cmath>

namespace pdtilc {

struct Surface {
  double c = 0.0, a = 0.0, b = 0.0, lam = 0.5, alpha = 0.0, epsl = 0.0;  // epsl = ε^λ
  bool root = true;                                                      // λ = 1/2: |e|^λ = √|e|

  Surface() = default;
  Surface(double c_, double a_, double b_, double lam_, double alpha_, double eps)
      : c(c_), a(a_), b(b_), lam(lam_), alpha(alpha_), epsl(std::pow(eps, lam_)), root(lam_ == 0.5) {}

  // |e|^λ: √ for λ = 1/2 (the same correctly rounded value as pow, and numpy's ** 0.5, at a fraction of the cost).
  double power(double ae) const { return root ? std::sqrt(ae) : std::pow(ae, lam); }

  // φ(e) and φ'(e) with one power: |e|^(1−λ) = |e|/|e|^λ, max(|e|, ε)^(−λ) = 1/max(|e|^λ, ε^λ).
  void phi(double e, double& phi_out, double& dphi_out) const {
    const double ae = std::abs(e);
    if (ae > 0.0) {
      const double p = power(ae);
      phi_out = c * (a * ae / p + b * ae * p);
      if (e < 0.0) phi_out = -phi_out;
      dphi_out = c * (a * (1.0 - lam) / std::max(p, epsl) + b * (1.0 + lam) * p);
    } else {
      phi_out = 0.0;
      dphi_out = c * a * (1.0 - lam) / epsl;
    }
  }
};

}  // namespace pdtilc
