#include "fitter/ffd_fit.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <Eigen/Dense>

#include "fitter/golden_section.h"
#include "fitter/rig_error.h"
#include "runtime/lattice_ffd.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"

namespace skinffd::fitter {

Status FfdProblem::Build(const BakedRig& rig, const runtime::Lattice& lattice,
                         std::span<const runtime::Driver> drivers, const std::vector<formats::Example>& examples,
                         uint32_t axes_mask, FfdProblem* out) {
  const runtime::Rig view = rig.view();
  const uint32_t V = rig.vertex_count, J = view.skeleton.joint_count, K = rig.influences;
  const uint32_t E = uint32_t(examples.size()), P = runtime::ControlPointCount(lattice);
  const uint32_t D = uint32_t(drivers.size());
  if (E == 0) return Status::Error("FFD fit needs at least one example");
  if (D == 0) return Status::Error("FFD fit needs at least one driver");
  if ((axes_mask & 7u) == 0) return Status::Error("FFD fit: no displacement axis is free");
  FfdProblem p;
  p.E_ = E, p.V_ = V, p.P_ = P, p.D_ = D;

  // Bernstein weight of every control point at every rest vertex.
  double frame[12], to_lattice[12];
  for (int i = 0; i < 12; ++i) frame[i] = (&lattice.frame.m[0][0])[i];
  if (!rigmath::AffineInverse(frame, to_lattice)) return Status::Error("FFD lattice frame is singular");
  p.basis_.assign(size_t(V) * P, 0.0);
  for (uint32_t v = 0; v < V; ++v) {
    const double rest[3] = {view.rest_positions[3 * v], view.rest_positions[3 * v + 1], view.rest_positions[3 * v + 2]};
    runtime::LatticeBasisWeights<double>(lattice, to_lattice, rest,
                                         std::span<double>(&p.basis_[size_t(v) * P], P), {});
  }

  // Blended skin matrix of every vertex in every example, from the runtime's
  // own forward kinematics and the baked weights.
  std::vector<uint32_t> joints;
  std::vector<double> weights;
  DequantisedWeights(rig, &joints, &weights);
  p.linear_.assign(size_t(E) * V * 9, 0.0);
  p.residual0_.assign(size_t(E) * V * 3, 0.0);
  p.angles_.assign(size_t(E) * D, 0.0);
  std::vector<runtime::Affine3f> globals(J), skin(J);
  std::vector<float> euler, translations;
  double max_angle = 0;
  for (uint32_t e = 0; e < E; ++e) {
    const formats::Example& ex = examples[e];
    if (ex.positions.size() != 3 * size_t(V))
      return Status::Error("example " + ex.name + " has the wrong vertex count");
    ToRuntimePose(ex.pose, &euler, &translations);
    const runtime::EulerPose pose{euler, translations};
    SKINFFD_RETURN_IF_ERROR(runtime::ValidatePose(view.skeleton, pose).WithContext("example " + ex.name));
    runtime::ComputeSkinMatrices(view.skeleton, pose, globals, skin);
    for (uint32_t d = 0; d < D; ++d) {
      const double angle = ex.pose.euler_rad[3 * drivers[d].joint + drivers[d].axis];
      p.angles_[size_t(e) * D + d] = angle;
      max_angle = std::max(max_angle, std::abs(angle));
    }
#pragma omp parallel for schedule(static)
    for (int64_t v = 0; v < int64_t(V); ++v) {
      double m[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (uint32_t k = 0; k < K; ++k) {
        const double w = weights[size_t(v) * K + k];
        const float* s = &skin[joints[size_t(v) * K + k]].m[0][0];
        for (int i = 0; i < 12; ++i) m[i] += w * s[i];
      }
      const size_t ev = size_t(e) * V + v;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) p.linear_[9 * ev + 3 * r + c] = m[4 * r + c];
      const double rest[3] = {view.rest_positions[3 * v], view.rest_positions[3 * v + 1],
                              view.rest_positions[3 * v + 2]};
      double x[3];
      rigmath::AffineTransformPoint(m, rest, x);
      for (int r = 0; r < 3; ++r) p.residual0_[3 * ev + r] = x[r] - ex.positions[3 * size_t(v) + r];
    }
  }

  // Free coefficients: an enabled axis of a control point some vertex feels.
  std::vector<bool> felt(P, false);
  for (uint32_t v = 0; v < V; ++v)
    for (uint32_t k = 0; k < P; ++k)
      if (p.basis_[size_t(v) * P + k] > 1e-12) felt[k] = true;
  p.free_.assign(size_t(3) * P * D, false);
  for (uint32_t d = 0; d < D; ++d)
    for (uint32_t k = 0; k < P; ++k)
      for (uint32_t a = 0; a < 3; ++a) {
        const uint32_t i = (d * P + k) * 3 + a;
        if (felt[k] && (axes_mask >> a & 1u)) {
          p.free_[i] = true;
          p.free_index_.push_back(i);
        }
      }
  const double diagonal = BoundingBoxDiagonal(std::vector<double>(view.rest_positions.begin(), view.rest_positions.end()));
  p.bracket_ = max_angle > 0 ? diagonal / max_angle : diagonal;
  *out = std::move(p);
  return Status::Ok();
}

template <typename F>
void FfdProblem::ForEachColumnEntry(uint32_t i, F&& f) const {
  const uint32_t a = i % 3, k = (i / 3) % P_, d = i / (3 * P_);
  for (uint32_t e = 0; e < E_; ++e) {
    const double angle = angles_[size_t(e) * D_ + d];
    if (angle == 0) continue;
    for (uint32_t v = 0; v < V_; ++v) {
      const double b = basis_[size_t(v) * P_ + k];
      if (b == 0) continue;
      const size_t ev = size_t(e) * V_ + v;
      const double s = angle * b;
      f(ev, s * linear_[9 * ev + a], s * linear_[9 * ev + 3 + a], s * linear_[9 * ev + 6 + a]);
    }
  }
}

double FfdProblem::Objective(std::span<const double> c) const {
  std::vector<double> r = residual0_;
  for (uint32_t i : free_index_) {
    if (c[i] == 0) continue;
    const double ci = c[i];
    ForEachColumnEntry(i, [&](size_t ev, double x, double y, double z) {
      r[3 * ev] += ci * x;
      r[3 * ev + 1] += ci * y;
      r[3 * ev + 2] += ci * z;
    });
  }
  double sum = 0;
  for (double v : r) sum += v * v;
  return sum;
}

Status FfdProblem::SolveExact(double regularization, std::vector<double>* coefficients) const {
  const size_t F = free_index_.size();
  coefficients->assign(free_.size(), 0.0);
  if (F == 0) return Status::Ok();
  // Position of each coefficient among the free ones (or -1).
  std::vector<int64_t> slot(free_.size(), -1);
  for (size_t f = 0; f < F; ++f) slot[free_index_[f]] = int64_t(f);

  // Normal matrix N[(d,k,a),(d',k',a')] = sum_e theta_ed theta_ed'
  //   * sum_v b_vk b_vk' (A_ev^T A_ev)[a,a'], built per example and axis pair
  // as the weighted Gram matrix U^T diag(S) U of the basis matrix U (V x P).
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> U(basis_.data(), V_, P_);
  Eigen::MatrixXd N = Eigen::MatrixXd::Zero(F, F);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(F);
  Eigen::VectorXd S(V_);
  Eigen::MatrixXd gram(P_, P_);
  Eigen::MatrixXd proj(V_, 3);
  for (uint32_t e = 0; e < E_; ++e) {
    for (uint32_t a = 0; a < 3; ++a) {
      for (uint32_t b = a; b < 3; ++b) {
        for (uint32_t v = 0; v < V_; ++v) {
          const double* A = &linear_[9 * (size_t(e) * V_ + v)];
          S[v] = A[a] * A[b] + A[3 + a] * A[3 + b] + A[6 + a] * A[6 + b];
        }
        gram.noalias() = U.transpose() * (S.asDiagonal() * U);
        for (uint32_t d = 0; d < D_; ++d) {
          for (uint32_t d2 = 0; d2 < D_; ++d2) {
            const double w = angles_[size_t(e) * D_ + d] * angles_[size_t(e) * D_ + d2];
            if (w == 0) continue;
            for (uint32_t k = 0; k < P_; ++k) {
              const int64_t row = slot[(d * P_ + k) * 3 + a];
              const int64_t row_t = slot[(d * P_ + k) * 3 + b];
              for (uint32_t k2 = 0; k2 < P_; ++k2) {
                const double g = w * gram(k, k2);
                const int64_t col = slot[(d2 * P_ + k2) * 3 + b];
                if (row >= 0 && col >= 0) N(row, col) += g;
                if (a != b) {  // the (b, a) block, from the same Gram matrix
                  const int64_t col_t = slot[(d2 * P_ + k2) * 3 + a];
                  if (row_t >= 0 && col_t >= 0) N(row_t, col_t) += g;
                }
              }
            }
          }
        }
      }
    }
    // rhs[(d,k,a)] = -sum_v theta_ed b_vk (A_ev^T r0_ev)[a]
    for (uint32_t v = 0; v < V_; ++v) {
      const size_t ev = size_t(e) * V_ + v;
      const double* A = &linear_[9 * ev];
      const double* r = &residual0_[3 * ev];
      for (int a = 0; a < 3; ++a) proj(v, a) = A[a] * r[0] + A[3 + a] * r[1] + A[6 + a] * r[2];
    }
    const Eigen::MatrixXd projected = U.transpose() * proj;  // P x 3
    for (uint32_t d = 0; d < D_; ++d) {
      const double angle = angles_[size_t(e) * D_ + d];
      for (uint32_t k = 0; k < P_; ++k)
        for (uint32_t a = 0; a < 3; ++a) {
          const int64_t row = slot[(d * P_ + k) * 3 + a];
          if (row >= 0) rhs[row] -= angle * projected(k, a);
        }
    }
  }
  const double mean_diagonal = N.diagonal().mean();
  if (!(mean_diagonal > 0)) return Status::Ok();  // no example moves the drivers: zero is optimal
  N.diagonal().array() += regularization * mean_diagonal;
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(N);
  if (ldlt.info() != Eigen::Success) return Status::Error("FFD normal equations could not be factorised");
  const Eigen::VectorXd solution = ldlt.solve(rhs);
  if (!solution.allFinite()) return Status::Error("FFD solve produced non-finite coefficients");
  for (size_t f = 0; f < F; ++f) (*coefficients)[free_index_[f]] = solution[f];
  return Status::Ok();
}

std::vector<GoldenStage> FfdProblem::SolveGolden(uint32_t sweeps, double relative_tolerance) const {
  std::vector<GoldenStage> stages;
  const double tolerance = relative_tolerance * bracket_;

  // Searches coefficient i given the residual r of the current coefficients c.
  auto search = [&](uint32_t i, const std::vector<double>& r, double current, uint32_t* evaluations) {
    auto objective = [&](double t) {
      const double delta = t - current;
      // Only vertices the column touches change; the rest of the sum is constant
      // and does not move the minimum, so it is left out.
      double changed = 0;
      ForEachColumnEntry(i, [&](size_t ev, double x, double y, double z) {
        const double rx = r[3 * ev] + delta * x, ry = r[3 * ev + 1] + delta * y, rz = r[3 * ev + 2] + delta * z;
        const double ox = r[3 * ev], oy = r[3 * ev + 1], oz = r[3 * ev + 2];
        changed += rx * rx + ry * ry + rz * rz - ox * ox - oy * oy - oz * oz;
      });
      return changed;
    };
    const GoldenSectionResult g = GoldenSectionMinimize(objective, -bracket_, bracket_, tolerance);
    *evaluations += g.evaluations;
    return g.x;
  };
  auto apply = [&](uint32_t i, double delta, std::vector<double>& r) {
    ForEachColumnEntry(i, [&](size_t ev, double x, double y, double z) {
      r[3 * ev] += delta * x;
      r[3 * ev + 1] += delta * y;
      r[3 * ev + 2] += delta * z;
    });
  };

  using Clock = std::chrono::steady_clock;
  auto seconds_since = [](Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); };

  {  // Each coefficient alone (others at zero), then all applied together.
    const auto start = Clock::now();
    GoldenStage stage{"each alone", std::vector<double>(free_.size(), 0.0), 0, 0};
    for (uint32_t i : free_index_) stage.coefficients[i] = search(i, residual0_, 0.0, &stage.evaluations);
    stage.seconds = seconds_since(start);
    stages.push_back(std::move(stage));
  }
  std::vector<double> c(free_.size(), 0.0), r = residual0_;
  for (uint32_t s = 1; s <= sweeps; ++s) {
    const auto start = Clock::now();
    GoldenStage stage{"sweep " + std::to_string(s), {}, 0, 0};
    for (uint32_t i : free_index_) {
      const double found = search(i, r, c[i], &stage.evaluations);
      apply(i, found - c[i], r);
      c[i] = found;
    }
    stage.coefficients = c;
    stage.seconds = seconds_since(start);
    stages.push_back(std::move(stage));
  }
  return stages;
}

}  // namespace skinffd::fitter
