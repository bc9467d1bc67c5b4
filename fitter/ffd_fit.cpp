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

namespace {
constexpr int kPairs[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
}  // namespace

Status FfdProblem::Build(const BakedRig& rig, const runtime::Lattice& lattice,
                         const std::vector<formats::Example>& examples, FfdProblem* out) {
  const runtime::Rig view = rig.view();
  const uint32_t V = rig.vertex_count, J = view.skeleton.joint_count, K = rig.influences;
  const uint32_t E = uint32_t(examples.size()), P = runtime::ControlPointCount(lattice);
  if (E == 0) return Status::Error("FFD fit needs at least one example");
  FfdProblem p;
  p.E_ = E, p.V_ = V, p.P_ = P, p.J_ = J;
  p.grid_ = {runtime::ControlPointsAlong(lattice, 0), runtime::ControlPointsAlong(lattice, 1),
             runtime::ControlPointsAlong(lattice, 2)};

  // Bernstein weight of every control point at every rest vertex.
  double frame[12], to_lattice[12];
  for (int i = 0; i < 12; ++i) frame[i] = (&lattice.frame.m[0][0])[i];
  if (!rigmath::AffineInverse(frame, to_lattice)) return Status::Error("FFD lattice frame is singular");
  p.basis_.assign(size_t(V) * P, 0.0);
  for (uint32_t v = 0; v < V; ++v) {
    const double rest[3] = {view.rest_positions[3 * v], view.rest_positions[3 * v + 1], view.rest_positions[3 * v + 2]};
    runtime::LatticeBasisWeights<double>(lattice, to_lattice, rest, std::span<double>(&p.basis_[size_t(v) * P], P),
                                         {});
  }
  p.felt_.assign(P, false);
  for (uint32_t v = 0; v < V; ++v)
    for (uint32_t k = 0; k < P; ++k)
      if (p.basis_[size_t(v) * P + k] > 1e-12) p.felt_[k] = true;

  // Blended skin matrix of every vertex in every example, from the runtime's
  // own forward kinematics and the baked weights.
  std::vector<uint32_t> joints;
  std::vector<double> weights;
  DequantisedWeights(rig, &joints, &weights);
  p.linear_.assign(size_t(E) * V * 9, 0.0);
  p.residual0_.assign(size_t(E) * V * 3, 0.0);
  std::vector<runtime::Affine3f> globals(J), skin(J);
  std::vector<float> euler, translations;
  for (uint32_t e = 0; e < E; ++e) {
    const formats::Example& ex = examples[e];
    if (ex.positions.size() != 3 * size_t(V))
      return Status::Error("example " + ex.name + " has the wrong vertex count");
    ToRuntimePose(ex.pose, &euler, &translations);
    const runtime::EulerPose pose{euler, translations};
    SKINFFD_RETURN_IF_ERROR(runtime::ValidatePose(view.skeleton, pose).WithContext("example " + ex.name));
    runtime::ComputeSkinMatrices(view.skeleton, pose, globals, skin);
    p.euler_.insert(p.euler_.end(), euler.begin(), euler.end());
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

  // Per example: U^T diag(S_ab) U with S_ab[v] = (A_ev^T A_ev)[a, b], and
  // U^T (A_ev^T r0_ev): everything the normal equations need, for any
  // drivers, model, regularisation or subset of examples.
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> U(p.basis_.data(), V, P);
  // A B-spline lattice's rows are sparse (at most 64 control points felt per
  // vertex): accumulate outer products of the non-zeros, O(V * nnz^2), rather
  // than the dense product, O(V * P^2).
  std::vector<uint32_t> row_start{0}, nz_index;
  std::vector<double> nz_value;
  for (uint32_t v = 0; v < V; ++v) {
    for (uint32_t k = 0; k < P; ++k)
      if (p.basis_[size_t(v) * P + k] != 0) {
        nz_index.push_back(k);
        nz_value.push_back(p.basis_[size_t(v) * P + k]);
      }
    row_start.push_back(uint32_t(nz_index.size()));
  }
  const bool sparse = nz_index.size() < size_t(V) * P / 4;
  Eigen::VectorXd S(V);
  Eigen::MatrixXd proj(V, 3);
  for (uint32_t e = 0; e < E; ++e) {
    for (const auto& pair : kPairs) {
      const int a = pair[0], b = pair[1];
      for (uint32_t v = 0; v < V; ++v) {
        const double* A = &p.linear_[9 * (size_t(e) * V + v)];
        S[v] = A[a] * A[b] + A[3 + a] * A[3 + b] + A[6 + a] * A[6 + b];
      }
      if (!sparse) {
        p.gram_.push_back(U.transpose() * (S.asDiagonal() * U));
        continue;
      }
      Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(P, P);
      for (uint32_t v = 0; v < V; ++v)
        for (uint32_t x = row_start[v]; x < row_start[v + 1]; ++x) {
          const double sx = S[v] * nz_value[x];
          for (uint32_t y = row_start[v]; y < row_start[v + 1]; ++y) gram(nz_index[x], nz_index[y]) += sx * nz_value[y];
        }
      p.gram_.push_back(std::move(gram));
    }
    for (uint32_t v = 0; v < V; ++v) {
      const size_t ev = size_t(e) * V + v;
      const double* A = &p.linear_[9 * ev];
      const double* r = &p.residual0_[3 * ev];
      for (int a = 0; a < 3; ++a) proj(v, a) = A[a] * r[0] + A[3 + a] * r[1] + A[6 + a] * r[2];
    }
    p.projected_.push_back(U.transpose() * proj);
  }
  p.diagonal_ = BoundingBoxDiagonal(std::vector<double>(view.rest_positions.begin(), view.rest_positions.end()));
  *out = std::move(p);
  return Status::Ok();
}

Status FfdProblem::Build(const BakedRig& rig, const runtime::Lattice& lattice,
                         std::span<const runtime::Driver> drivers, std::span<const float> keys,
                         const std::vector<formats::Example>& examples, uint32_t axes_mask, FfdProblem* out) {
  SKINFFD_RETURN_IF_ERROR(Build(rig, lattice, examples, out));
  return out->SetDrivers(drivers, keys, axes_mask);
}

Status FfdProblem::SetDrivers(std::span<const runtime::Driver> drivers, std::span<const float> keys,
                              uint32_t axes_mask) {
  if (drivers.empty()) return Status::Error("FFD fit needs at least one driver");
  if ((axes_mask & 7u) == 0) return Status::Error("FFD fit: no displacement axis is free");
  uint32_t F = 0;
  std::vector<bool> basis_free;
  for (const runtime::Driver& d : drivers) {
    if (d.joint >= J_ || d.axis > 2) return Status::Error("FFD fit: a driver names a joint or axis out of range");
    const bool table = d.model == uint32_t(runtime::DriverModel::kTable);
    if (table && (d.key_count < 2 || size_t(d.key_offset) + d.key_count > keys.size()))
      return Status::Error("FFD fit: a table driver's keys are out of range");
    for (uint32_t i = 0; i < runtime::DriverBasisCount(d); ++i)
      basis_free.push_back(!table || keys[d.key_offset + i] != 0.0f);
    F += runtime::DriverBasisCount(d);
  }
  F_ = F;
  drivers_.assign(drivers.begin(), drivers.end());
  // Activations from the float angles, as the runtime computes them.
  activations_.assign(size_t(E_) * F, 0.0);
  double max_activation = 0;
  for (uint32_t e = 0; e < E_; ++e) {
    double* activation = &activations_[size_t(e) * F];
    for (const runtime::Driver& d : drivers) {
      runtime::DriverBasisActivations<double>(d, keys.data(), euler_[size_t(e) * 3 * J_ + 3 * d.joint + d.axis],
                                              activation);
      for (uint32_t i = 0; i < runtime::DriverBasisCount(d); ++i)
        max_activation = std::max(max_activation, std::abs(activation[i]));
      activation += runtime::DriverBasisCount(d);
    }
  }
  free_.assign(size_t(3) * P_ * F, false);
  free_index_.clear();
  for (uint32_t f = 0; f < F; ++f)
    for (uint32_t k = 0; k < P_; ++k)
      for (uint32_t a = 0; a < 3; ++a) {
        const uint32_t i = (f * P_ + k) * 3 + a;
        if (basis_free[f] && felt_[k] && (axes_mask >> a & 1u)) {
          free_[i] = true;
          free_index_.push_back(i);
        }
      }
  bracket_ = max_activation > 0 ? diagonal_ / max_activation : diagonal_;
  return Status::Ok();
}

template <typename F>
void FfdProblem::ForEachColumnEntry(uint32_t i, F&& f) const {
  const uint32_t a = i % 3, k = (i / 3) % P_, basis = i / (3 * P_);
  for (uint32_t e = 0; e < E_; ++e) {
    const double activation = activations_[size_t(e) * F_ + basis];
    if (activation == 0) continue;
    for (uint32_t v = 0; v < V_; ++v) {
      const double b = basis_[size_t(v) * P_ + k];
      if (b == 0) continue;
      const size_t ev = size_t(e) * V_ + v;
      const double s = activation * b;
      f(ev, s * linear_[9 * ev + a], s * linear_[9 * ev + 3 + a], s * linear_[9 * ev + 6 + a]);
    }
  }
}

double FfdProblem::Objective(std::span<const double> c, std::span<const uint8_t> use) const {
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
  for (uint32_t e = 0; e < E_; ++e) {
    if (!use.empty() && !use[e]) continue;
    for (size_t i = size_t(e) * 3 * V_; i < size_t(e + 1) * 3 * V_; ++i) sum += r[i] * r[i];
  }
  return sum;
}

Eigen::MatrixXd FfdProblem::SmoothnessMatrix() const {
  const size_t n = free_.size();
  Eigen::MatrixXd R = Eigen::MatrixXd::Zero(n, n);
  const uint32_t l = grid_[0] - 1, m = grid_[1] - 1, nz = grid_[2] - 1;  // last index per axis
  auto cp = [&](uint32_t i, uint32_t j, uint32_t k) { return i + grid_[0] * (j + grid_[1] * k); };
  // First differences along every lattice edge, per basis function and axis.
  for (uint32_t f = 0; f < F_; ++f)
    for (uint32_t k = 0; k <= nz; ++k)
      for (uint32_t j = 0; j <= m; ++j)
        for (uint32_t i = 0; i <= l; ++i) {
          const uint32_t here = cp(i, j, k);
          const uint32_t next[3] = {i < l ? cp(i + 1, j, k) : here, j < m ? cp(i, j + 1, k) : here,
                                    k < nz ? cp(i, j, k + 1) : here};
          for (uint32_t there : next) {
            if (there == here) continue;
            for (uint32_t a = 0; a < 3; ++a) {
              const size_t x = (size_t(f) * P_ + here) * 3 + a, y = (size_t(f) * P_ + there) * 3 + a;
              R(x, x) += 1;
              R(y, y) += 1;
              R(x, y) -= 1;
              R(y, x) -= 1;
            }
          }
        }
  // Second differences across consecutive keys of every table driver.
  uint32_t first = 0;
  for (const runtime::Driver& d : drivers_) {
    const uint32_t count = runtime::DriverBasisCount(d);
    for (uint32_t b = first + 1; b + 1 < first + count; ++b)
      for (uint32_t k = 0; k < P_; ++k)
        for (uint32_t a = 0; a < 3; ++a) {
          const size_t idx[3] = {(size_t(b - 1) * P_ + k) * 3 + a, (size_t(b) * P_ + k) * 3 + a,
                                 (size_t(b + 1) * P_ + k) * 3 + a};
          const double w[3] = {1, -2, 1};
          for (int x = 0; x < 3; ++x)
            for (int y = 0; y < 3; ++y) R(idx[x], idx[y]) += w[x] * w[y];
        }
    first += count;
  }
  return R;
}

Status FfdProblem::SolveExact(const FfdRegularization& regularization, std::vector<double>* coefficients,
                              std::span<const uint8_t> use) const {
  const size_t F = free_index_.size();
  coefficients->assign(free_.size(), 0.0);
  if (F == 0) return Status::Ok();
  if (F > kMaxExactCoefficients)
    return Status::Error("FFD fit: " + std::to_string(F) + " free coefficients exceed the exact solver's limit of " +
                         std::to_string(kMaxExactCoefficients) + "; use fewer lattice divisions, keys or drivers");
  // Position of each coefficient among the free ones (or -1).
  std::vector<int64_t> slot(free_.size(), -1);
  for (size_t f = 0; f < F; ++f) slot[free_index_[f]] = int64_t(f);

  // N[(f,k,a),(f',k',a')] = sum_e alpha_ef alpha_ef' gram_e,aa'(k, k'), and
  // rhs[(f,k,a)] = -sum_e alpha_ef projected_e(k, a).
  Eigen::MatrixXd N = Eigen::MatrixXd::Zero(F, F);
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(F);
  for (uint32_t e = 0; e < E_; ++e) {
    if (!use.empty() && !use[e]) continue;
    const double* alpha = &activations_[size_t(e) * F_];
    for (int pair = 0; pair < 6; ++pair) {
      const int a = kPairs[pair][0], b = kPairs[pair][1];
      const Eigen::MatrixXd& gram = gram_[size_t(e) * 6 + pair];
      for (uint32_t f = 0; f < F_; ++f) {
        if (alpha[f] == 0) continue;
        for (uint32_t f2 = 0; f2 < F_; ++f2) {
          const double w = alpha[f] * alpha[f2];
          if (w == 0) continue;
          for (uint32_t k = 0; k < P_; ++k) {
            const int64_t row_a = slot[(f * P_ + k) * 3 + a], row_b = slot[(f * P_ + k) * 3 + b];
            for (uint32_t k2 = 0; k2 < P_; ++k2) {
              const double g = w * gram(k, k2);
              const int64_t col_b = slot[(f2 * P_ + k2) * 3 + b];
              if (row_a >= 0 && col_b >= 0) N(row_a, col_b) += g;
              if (a != b) {  // the (b, a) block, from the same Gram matrix
                const int64_t col_a = slot[(f2 * P_ + k2) * 3 + a];
                if (row_b >= 0 && col_a >= 0) N(row_b, col_a) += g;
              }
            }
          }
        }
      }
    }
    for (uint32_t f = 0; f < F_; ++f)
      for (uint32_t k = 0; k < P_; ++k)
        for (uint32_t a = 0; a < 3; ++a) {
          const int64_t row = slot[(f * P_ + k) * 3 + a];
          if (row >= 0) rhs[row] -= alpha[f] * projected_[e](k, a);
        }
  }
  const double mean_diagonal = N.diagonal().mean();
  if (!(mean_diagonal > 0)) return Status::Ok();  // no example moves the drivers: zero is optimal
  N.diagonal().array() += regularization.ridge * mean_diagonal;
  if (regularization.smoothness > 0) {
    const Eigen::MatrixXd R = SmoothnessMatrix();
    Eigen::MatrixXd Rf(F, F);
    for (size_t x = 0; x < F; ++x)
      for (size_t y = 0; y < F; ++y) Rf(x, y) = R(free_index_[x], free_index_[y]);
    const double r_mean = Rf.diagonal().mean();
    if (r_mean > 0) N += (regularization.smoothness * mean_diagonal / r_mean) * Rf;
  }
  // The ridge makes N positive definite: Cholesky (blocked, the fastest
  // dense factorisation), with LDLT as the fallback for rounding trouble.
  Eigen::VectorXd solution;
  const Eigen::LLT<Eigen::MatrixXd> llt(N);
  if (llt.info() == Eigen::Success) {
    solution = llt.solve(rhs);
  } else {
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(N);
    if (ldlt.info() != Eigen::Success) return Status::Error("FFD normal equations could not be factorised");
    solution = ldlt.solve(rhs);
  }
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

void FfdProblem::RestOffsets(std::span<const double> c, std::vector<double>* offsets) const {
  offsets->assign(size_t(E_) * 3 * V_, 0.0);
  for (uint32_t e = 0; e < E_; ++e) {
    const double* alpha = &activations_[size_t(e) * F_];
    for (uint32_t f = 0; f < F_; ++f) {
      if (alpha[f] == 0) continue;
      for (uint32_t v = 0; v < V_; ++v) {
        double* out = &(*offsets)[size_t(e) * 3 * V_ + 3 * v];
        for (uint32_t k = 0; k < P_; ++k) {
          const double b = basis_[size_t(v) * P_ + k];
          if (b == 0) continue;
          const double* ck = &c[(size_t(f) * P_ + k) * 3];
          for (int a = 0; a < 3; ++a) out[a] += alpha[f] * b * ck[a];
        }
      }
    }
  }
}

}  // namespace skinffd::fitter
