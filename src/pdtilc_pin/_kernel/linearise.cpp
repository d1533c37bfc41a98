// The linearisation of a finished trial (linearise.hpp): the C++ twin of pdtilc_pin/linearise.py.
//
// At every RK4 stage of the controller's model, f(x) = (q̇, q̈) with q̈ = ABA(q, q̇, τ) and
//   ∂f/∂x = [[0, I], [∂q̈/∂q + M⁻¹·Gp, ∂q̈/∂q̇ + M⁻¹·Gd]],   ∂f/∂u = [[0], [M⁻¹]]
// (Gp = Gd = 0 inside a held digital period), from pinocchio::computeABADerivatives, which fills
// ddq_dq, ddq_dv and the UPPER triangle of Minv (mirrored here). Through one RK4 step, with
// F_j, E_j at stage j and the stage states replayed exactly as the trial was simulated:
//   K1 = F1, K2 = F2·(I + h/2·K1), K3 = F3·(I + h/2·K2), K4 = F4·(I + h·K3),
//   Φ = I + h/6·(K1 + 2K2 + 2K3 + K4),
//   g1 = h/6·(E1 + 2·d21 + 2·d31 + c4·d31), d21 = c2·E1, d31 = c3·d21,
//   g2 = h/6·(2·E2 + 2·d32 + c4·d32), d32 = c3·E2,  g3 = h/6·(2·E3 + c4·E3),  g4 = h/6·E4,
// c2 = h/2·F2, c3 = h/2·F3, c4 = h·F4 (the same algebra, in the same order, as linearise.py).
// Only the library's instantiation computeABADerivatives(Ref<const VectorXd> ×3) is called.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba-derivatives.hpp>

#include <Eigen/LU>

#include <stdexcept>
#include <vector>

#include "linearise.hpp"
#include "model.hpp"

namespace pdtilc {

namespace {

using CRef = Eigen::Ref<const Vec>;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// One RK4 step's Jacobians and the stage buffers (sized once).
struct Step {
  int n;
  Mat F1, F2, F3, F4, K, Kacc, phi, E1, E2, E3, E4, d21, d31, d32, g1, g2, g3, g4, I;
  Vec a1, a2, a3, a4, q2, v2, q3, v3, q4, v4, qn, vn, tau;
  explicit Step(int n_)
      : n(n_), F1(Mat::Zero(2 * n_, 2 * n_)), F2(F1), F3(F1), F4(F1), K(F1), Kacc(F1), phi(F1),
        E1(Mat::Zero(2 * n_, n_)), E2(E1), E3(E1), E4(E1), d21(E1), d31(E1), d32(E1), g1(E1), g2(E1), g3(E1),
        g4(E1), I(Mat::Identity(2 * n_, 2 * n_)), a1(Vec::Zero(n_)), a2(a1), a3(a1), a4(a1), q2(a1), v2(a1),
        q3(a1), v3(a1), q4(a1), v4(a1), qn(a1), vn(a1), tau(a1) {}
};

}  // namespace

struct Lineariser::Impl {
  pinocchio::Model model;
  pinocchio::Data data;
  Mat Minv;
  explicit Impl(const ModelSpec& s) : model(build_model(s)), data(model), Minv(model.nv, model.nv) {}

  // q̈ into a, F = ∂f/∂x (with the stage feedback Gp, Gd unless null) and E = [0; M⁻¹] at (q, q̇, τ).
  void stage(const Vec& q, const Vec& v, const Vec& tau, const Mat* Gp, const Mat* Gd, Vec& a, Mat& F, Mat& E) {
    const int n = model.nv;
    pinocchio::computeABADerivatives(model, data, CRef(q), CRef(v), CRef(tau));
    Minv = data.Minv;
    Minv.triangularView<Eigen::StrictlyLower>() = Minv.transpose();
    a = data.ddq;
    F.setZero();
    F.topRightCorner(n, n).setIdentity();
    F.bottomLeftCorner(n, n) = data.ddq_dq;
    F.bottomRightCorner(n, n) = data.ddq_dv;
    if (Gp != nullptr) {
      F.bottomLeftCorner(n, n).noalias() += Minv * *Gp;
      F.bottomRightCorner(n, n).noalias() += Minv * *Gd;
    }
    E.topRows(n).setZero();
    E.bottomRows(n) = Minv;
  }
};

Lineariser::Lineariser(const ModelSpec& model) : impl_(std::make_unique<Impl>(model)) {}
Lineariser::~Lineariser() = default;
int Lineariser::nv() const { return impl_->model.nv; }

namespace {

// One RK4 step from (q, v) with step h: the stage torques from torque(j, q_j, v_j, tau) (j = 0..3);
// fills s.phi, s.g1..g4, s.qn, s.vn.
template <class Impl, class Torque>
void rk4_jacobians(Impl& m, Step& s, const Vec& q, const Vec& v, double h, const Mat* Gp, const Mat* Gd,
                   Torque&& torque) {
  torque(0, q, v, s.tau);
  m.stage(q, v, s.tau, Gp, Gd, s.a1, s.F1, s.E1);
  s.q2 = q + 0.5 * h * v;
  s.v2 = v + 0.5 * h * s.a1;
  torque(1, s.q2, s.v2, s.tau);
  m.stage(s.q2, s.v2, s.tau, Gp, Gd, s.a2, s.F2, s.E2);
  s.q3 = q + 0.5 * h * s.v2;
  s.v3 = v + 0.5 * h * s.a2;
  torque(2, s.q3, s.v3, s.tau);
  m.stage(s.q3, s.v3, s.tau, Gp, Gd, s.a3, s.F3, s.E3);
  s.q4 = q + h * s.v3;
  s.v4 = v + h * s.a3;
  torque(3, s.q4, s.v4, s.tau);
  m.stage(s.q4, s.v4, s.tau, Gp, Gd, s.a4, s.F4, s.E4);
  s.qn = q + h / 6.0 * (v + 2.0 * s.v2 + 2.0 * s.v3 + s.v4);
  s.vn = v + h / 6.0 * (s.a1 + 2.0 * s.a2 + 2.0 * s.a3 + s.a4);
  // Φ = I + h/6·(K1 + 2K2 + 2K3 + K4)
  s.Kacc = s.F1;                                   // K1
  s.K.noalias() = s.F2 * (s.I + 0.5 * h * s.F1);   // K2
  s.Kacc += 2.0 * s.K;
  s.phi.noalias() = s.F3 * (s.I + 0.5 * h * s.K);  // K3 (phi as scratch)
  s.Kacc += 2.0 * s.phi;
  s.K.noalias() = s.F4 * (s.I + h * s.phi);        // K4
  s.Kacc += s.K;
  s.phi = s.I + h / 6.0 * s.Kacc;
  // The inputs' columns.
  s.d21.noalias() = (0.5 * h) * (s.F2 * s.E1);
  s.d31.noalias() = (0.5 * h) * (s.F3 * s.d21);
  s.g1 = s.E1 + 2.0 * s.d21 + 2.0 * s.d31;
  s.g1.noalias() += h * (s.F4 * s.d31);
  s.g1 *= h / 6.0;
  s.d32.noalias() = (0.5 * h) * (s.F3 * s.E2);
  s.g2 = 2.0 * s.E2 + 2.0 * s.d32;
  s.g2.noalias() += h * (s.F4 * s.d32);
  s.g2 *= h / 6.0;
  s.g3 = 2.0 * s.E3;
  s.g3.noalias() += h * (s.F4 * s.E3);
  s.g3 *= h / 6.0;
  s.g4 = h / 6.0 * s.E4;
}

}  // namespace

long Lineariser::digital(int N, const double* q, const double* v, const double* torque, const Mat& Gp,
                         const Mat& Gd, double period, int substeps, const double* dist, double* A, double* B) {
  Impl& m = *impl_;
  const int n = m.model.nv, nx = 2 * n, sub = substeps;
  const double h = period / sub;
  Step s(n);
  Mat phi(nx, nx), gam(nx, n), GpGd(n, nx), Ai(nx, nx), tmp(nx, n);
  GpGd << Gp, Gd;
  Vec qs(n), vs(n), held(n);
  long bad = -1;
  for (int i = 0; i < N; ++i) {
    qs = Eigen::Map<const Vec>(q + static_cast<long>(i) * n, n);
    vs = Eigen::Map<const Vec>(v + static_cast<long>(i) * n, n);
    held = Eigen::Map<const Vec>(torque + static_cast<long>(i) * n, n);
    phi.setIdentity();
    gam.setZero();
    for (int k = 0; k < sub; ++k) {
      const long base = 2L * sub * i + 2L * k;
      rk4_jacobians(m, s, qs, vs, h, nullptr, nullptr, [&](int j, const Vec&, const Vec&, Vec& tau) {
        tau = held;
        if (dist != nullptr) tau += Eigen::Map<const Vec>(dist + (base + (j == 0 ? 0 : j == 3 ? 2 : 1)) * n, n);
      });
      calls_ += 4;
      qs = s.qn;
      vs = s.vn;
      Ai.noalias() = s.phi * phi;
      phi = Ai;
      tmp.noalias() = s.phi * gam;
      gam = tmp + s.g1 + s.g2 + s.g3 + s.g4;
    }
    Ai = phi;
    Ai.noalias() += gam * GpGd;
    Eigen::Map<RowMat>(A + static_cast<long>(i) * nx * nx, nx, nx) = Ai;
    Eigen::Map<RowMat>(B + static_cast<long>(i) * nx * n, nx, n) = gam;
    if (bad < 0 && !(Ai.allFinite() && gam.allFinite())) bad = i;
  }
  return bad;
}

long Lineariser::ideal(int N, const double* q, const double* v, const double* memory, const double* qd,
                       const double* vd, const Mat& Gp, const Mat& Gd, double dt, const double* dist, double* A,
                       double* B, double* B1) {
  Impl& m = *impl_;
  const int n = m.model.nv, nx = 2 * n;
  Step s(n);
  Mat Bi(nx, n), B1i(nx, n);
  Vec qs(n), vs(n), u0(n), u1(n), mid(n);
  long bad = -1;
  for (int i = 0; i < N; ++i) {
    qs = Eigen::Map<const Vec>(q + static_cast<long>(i) * n, n);
    vs = Eigen::Map<const Vec>(v + static_cast<long>(i) * n, n);
    u0 = Eigen::Map<const Vec>(memory + static_cast<long>(i) * n, n);
    u1 = Eigen::Map<const Vec>(memory + static_cast<long>(i + 1) * n, n);
    mid = 0.5 * (u0 + u1);
    rk4_jacobians(m, s, qs, vs, dt, &Gp, &Gd, [&](int j, const Vec& qj, const Vec& vj, Vec& tau) {
      const long r = 2L * i + (j == 0 ? 0 : j == 3 ? 2 : 1);
      tau = j == 0 ? u0 : j == 3 ? u1 : mid;
      tau.noalias() += Gp * (qj - Eigen::Map<const Vec>(qd + r * n, n));
      tau.noalias() += Gd * (vj - Eigen::Map<const Vec>(vd + r * n, n));
      if (dist != nullptr) tau += Eigen::Map<const Vec>(dist + r * n, n);
    });
    calls_ += 4;
    Bi = s.g1 + 0.5 * (s.g2 + s.g3);
    B1i = s.g4 + 0.5 * (s.g2 + s.g3);
    Eigen::Map<RowMat>(A + static_cast<long>(i) * nx * nx, nx, nx) = s.phi;
    Eigen::Map<RowMat>(B + static_cast<long>(i) * nx * n, nx, n) = Bi;
    Eigen::Map<RowMat>(B1 + static_cast<long>(i) * nx * n, nx, n) = B1i;
    if (bad < 0 && !(s.phi.allFinite() && Bi.allFinite() && B1i.allFinite())) bad = i;
  }
  return bad;
}

void lifted_forward(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* du,
                    double* y) {
  Vec xi = Vec::Zero(nx), next(nx);
  for (int j = 0; j < J; ++j) {
    Eigen::Map<const RowMat> Aj(A + static_cast<long>(j) * nx * nx, nx, nx);
    Eigen::Map<const RowMat> Bj(B + static_cast<long>(j) * nx * n, nx, n);
    next.noalias() = Aj * xi;
    next.noalias() += Bj * Eigen::Map<const Vec>(du + static_cast<long>(j) * n, n);
    xi.swap(next);
    Eigen::Map<Vec>(y + static_cast<long>(j + 1 - offset) * p, p) = xi.head(p);
  }
}

void lifted_adjoint(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* lam,
                    double* g) {
  Vec mu = Vec::Zero(nx), next(nx);
  for (int j = J - 1; j >= 0; --j) {
    Eigen::Map<const RowMat> Aj(A + static_cast<long>(j) * nx * nx, nx, nx);
    Eigen::Map<const RowMat> Bj(B + static_cast<long>(j) * nx * n, nx, n);
    mu.head(p) += Eigen::Map<const Vec>(lam + static_cast<long>(j + 1 - offset) * p, p);
    Eigen::Map<Vec>(g + static_cast<long>(j) * n, n).noalias() = Bj.transpose() * mu;
    next.noalias() = Aj.transpose() * mu;
    mu.swap(next);
  }
}

long lifted_norm_optimal(int J, int nx, int n, int p, int offset, const double* A, const double* B, const double* e,
                         const double* u, const double* Q, const double* R, const double* S, const double* w,
                         double* du) {
  const Eigen::Map<const RowMat> Qm(Q, p, p), Rm(R, n, n), Sm(S, n, n);
  Mat CQC = Mat::Zero(nx, nx);
  CQC.topLeftCorner(p, p) = Qm;
  std::vector<double> Kg(static_cast<size_t>(J) * n * nx), kg(static_cast<size_t>(J) * n);
  const auto err = [&](int row) { return Eigen::Map<const Vec>(e + static_cast<long>(row) * p, p); };
  Mat P = w[J - offset] * CQC, PB(nx, n), H(n, n), L(n, nx), rhs(n, nx + 1), sol(n, nx + 1), T(nx, nx);
  Vec pv = Vec::Zero(nx), tmp(nx);
  pv.head(p) = w[J - offset] * (Qm * err(J - offset));
  const Mat RS = Rm + Sm;
  Eigen::PartialPivLU<Mat> lu(n);
  for (int j = J - 1; j >= 0; --j) {
    Eigen::Map<const RowMat> Aj(A + static_cast<long>(j) * nx * nx, nx, nx);
    Eigen::Map<const RowMat> Bj(B + static_cast<long>(j) * nx * n, nx, n);
    PB.noalias() = P * Bj;
    H = RS;
    H.noalias() += Bj.transpose() * PB;
    L.noalias() = PB.transpose() * Aj;
    rhs.leftCols(nx) = L;
    rhs.col(nx).noalias() = Bj.transpose() * pv;
    rhs.col(nx).noalias() += Sm * Eigen::Map<const Vec>(u + static_cast<long>(j) * n, n);
    lu.compute(H);
    sol.noalias() = lu.solve(rhs);
    if (!sol.allFinite()) return j;
    Eigen::Map<RowMat> Kj(Kg.data() + static_cast<size_t>(j) * n * nx, n, nx);
    Eigen::Map<Vec> kj(kg.data() + static_cast<size_t>(j) * n, n);
    Kj = sol.leftCols(nx);
    kj = sol.col(nx);
    T.noalias() = Aj.transpose() * P * Aj;
    T.noalias() -= L.transpose() * Kj;
    P = 0.5 * (T + T.transpose());
    tmp.noalias() = Aj.transpose() * pv;
    tmp.noalias() -= L.transpose() * kj;
    pv = tmp;
    if (j >= 1) {
      P += w[j - offset] * CQC;
      pv.head(p) += w[j - offset] * (Qm * err(j - offset));
    }
  }
  Vec xi = Vec::Zero(nx), next(nx);
  for (int j = 0; j < J; ++j) {
    Eigen::Map<const RowMat> Aj(A + static_cast<long>(j) * nx * nx, nx, nx);
    Eigen::Map<const RowMat> Bj(B + static_cast<long>(j) * nx * n, nx, n);
    Eigen::Map<const RowMat> Kj(Kg.data() + static_cast<size_t>(j) * n * nx, n, nx);
    Eigen::Map<Vec> dj(du + static_cast<long>(j) * n, n);
    dj.noalias() = -(Kj * xi);
    dj -= Eigen::Map<const Vec>(kg.data() + static_cast<size_t>(j) * n, n);
    next.noalias() = Aj * xi;
    next.noalias() += Bj * dj;
    xi.swap(next);
  }
  return -1;
}

}  // namespace pdtilc
