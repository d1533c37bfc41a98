// The predefined-time surface's φ and φ' for the compiled kernel: the C++ twin of
// pdtilc_pin/surface.py (PredefinedTimeSurface.phi / dphi), pinned to it by the engine tests.
#pragma once

#include <algorithm>
#include <cmath>

namespace pdtilc {

struct Surface {
  double c, a, b, lam, alpha, epsl;  // epsl = ε^λ

  // φ(e) and φ'(e) with one pow: |e|^(1−λ) = |e|/|e|^λ, max(|e|, ε)^(−λ) = 1/max(|e|^λ, ε^λ).
  void phi(double e, double& phi_out, double& dphi_out) const {
    const double ae = std::abs(e);
    if (ae > 0.0) {
      const double p = std::pow(ae, lam);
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
