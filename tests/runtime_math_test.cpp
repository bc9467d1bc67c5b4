// SPDX-License-Identifier: MIT
#include <cmath>
#include <algorithm>
#include <cstdio>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "runtime/rig.h"
#include "runtime/rig_math.h"
#include "runtime/skeleton_pose.h"

namespace skinffd {
namespace {

// Row-major 3x3 products of elementary rotations, built independently of
// the quaternion code.
void Rx(double a, double* r) {
  const double c = std::cos(a), s = std::sin(a);
  const double m[9] = {1, 0, 0, 0, c, -s, 0, s, c};
  std::copy(m, m + 9, r);
}
void Ry(double a, double* r) {
  const double c = std::cos(a), s = std::sin(a);
  const double m[9] = {c, 0, s, 0, 1, 0, -s, 0, c};
  std::copy(m, m + 9, r);
}
void Rz(double a, double* r) {
  const double c = std::cos(a), s = std::sin(a);
  const double m[9] = {c, -s, 0, s, c, 0, 0, 0, 1};
  std::copy(m, m + 9, r);
}
void Mul3(const double* a, const double* b, double* out) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

TEST(RigMath, QuatFromEulerIsRzRyRx) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> angle(-3.0, 3.0);
  for (int trial = 0; trial < 100; ++trial) {
    const double e[3] = {angle(rng), angle(rng), angle(rng)};
    double x[9], y[9], z[9], zy[9], expected[9], q[4], actual[9];
    Rx(e[0], x);
    Ry(e[1], y);
    Rz(e[2], z);
    Mul3(z, y, zy);
    Mul3(zy, x, expected);
    rigmath::QuatFromEulerXyz(e, q);
    rigmath::QuatToMatrix(q, actual);
    for (int i = 0; i < 9; ++i) EXPECT_NEAR(actual[i], expected[i], 1e-12);
  }
}

// Euler XYZ from a quaternion returns the triple nearest rest: for any
// angles with |x| + |z| < pi (y anywhere in (-pi, pi)) it gives them back;
// otherwise it gives the rotation's other triple, checked by hand:
// (x - pi sgn x, sgn(y) pi - y, z - pi sgn z).
TEST(RigMath, EulerFromQuatReturnsTheTripleNearestRest) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> angle(-3.1, 3.1);
  const double pi = std::acos(-1.0);
  int near = 0, far = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const double e[3] = {angle(rng), angle(rng), angle(rng)};
    if (std::abs(std::abs(e[0]) + std::abs(e[2]) - pi) < 1e-3 || std::abs(std::abs(e[1]) - pi / 2) < 1e-3) continue;
    double q[4], back[3];
    rigmath::QuatFromEulerXyz(e, q);
    rigmath::EulerXyzFromQuat(q, back);
    double expected[3] = {e[0], e[1], e[2]};
    if (std::abs(e[0]) + std::abs(e[2]) > pi) {
      ++far;
      expected[0] = e[0] - std::copysign(pi, e[0]);
      expected[1] = std::copysign(pi, e[1]) - e[1];
      expected[2] = e[2] - std::copysign(pi, e[2]);
    } else {
      ++near;
    }
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(back[i], expected[i], 1e-8) << "trial " << trial << " axis " << i;
  }
  EXPECT_GT(near, 100);
  EXPECT_GT(far, 100);
  // The twist-arm's last example: 100 degrees about y alone.
  const double twist[3] = {0, 100 * pi / 180, 0};
  double q[4], back[3];
  rigmath::QuatFromEulerXyz(twist, q);
  rigmath::EulerXyzFromQuat(q, back);
  EXPECT_NEAR(back[0], 0, 1e-12);
  EXPECT_NEAR(back[1], twist[1], 1e-12);
  EXPECT_NEAR(back[2], 0, 1e-12);
}

// An Euler driver reads the rotation, not its encoding: a triple, the same
// triple plus or minus full turns, and the rotation's other triple (x + pi,
// pi - y, z + pi) read what the quaternion of that rotation reads. By hand:
// [170, 20, 170] degrees is [-10, 160, -10], so y reads 160 (it had read 20
// given as Euler angles and 160 as a quaternion).
TEST(DriverValue, EulerAndQuaternionEncodingsOfOneRotationReadAlike) {
  const double pi = std::acos(-1.0);
  auto read = [](uint32_t axis, const double* e) {
    runtime::Driver d;
    d.axis = axis;
    const float f[3] = {float(e[0]), float(e[1]), float(e[2])};
    return double(runtime::DriverValueFromEuler(d, f));
  };
  auto read_quaternion = [](uint32_t axis, const double* e) {
    runtime::Driver d;
    d.axis = axis;
    const float f[3] = {float(e[0]), float(e[1]), float(e[2])};
    float q[4];
    rigmath::QuatFromEulerXyz(f, q);
    return double(runtime::DriverValueFromRelativeRotation(d, q));
  };
  const double by_hand[3] = {170 * pi / 180, 20 * pi / 180, 170 * pi / 180};
  const double read_by_hand[3] = {-10 * pi / 180, 160 * pi / 180, -10 * pi / 180};
  for (uint32_t a = 0; a < 3; ++a) EXPECT_NEAR(read(a, by_hand), read_by_hand[a], 1e-5) << a;
  // y = +0 and -0 are one rotation: [100, +-0, 100] is [-80, 180, -80] either
  // way (the half turn's sign is + for a zero of either sign).
  for (const double zero : {0.0, -0.0}) {
    const double e[3] = {100 * pi / 180, zero, 100 * pi / 180};
    EXPECT_NEAR(read(0, e), -80 * pi / 180, 1e-5);
    EXPECT_NEAR(read(1, e), pi, 1e-5) << "y = " << (std::signbit(zero) ? "-0" : "+0");
    EXPECT_NEAR(read(2, e), -80 * pi / 180, 1e-5);
  }
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> angle(-3.1, 3.1);
  std::uniform_int_distribution<int> turns(-2, 2);
  int far = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const double e[3] = {angle(rng), angle(rng), angle(rng)};
    // Away from where the decomposition itself switches (rounding decides).
    if (std::abs(std::abs(e[0]) + std::abs(e[2]) - pi) < 1e-3 || std::abs(std::abs(e[1]) - pi / 2) < 1e-2) continue;
    far += std::abs(e[0]) + std::abs(e[2]) > pi;
    const double other[3] = {e[0] + pi, pi - e[1], e[2] + pi};
    for (const double* triple : {e, other})
      for (int k = 0; k < 3; ++k) {
        double shifted[3];
        for (int c = 0; c < 3; ++c) shifted[c] = triple[c] + 2 * pi * turns(rng);
        for (uint32_t a = 0; a < 3; ++a)
          EXPECT_NEAR(read(a, shifted), read_quaternion(a, e), 2e-5) << "trial " << trial << " axis " << a;
      }
  }
  EXPECT_GT(far, 100);
}

// A half turn has two encodings that must read alike: -180 and +180
// degrees (one Euler angle), q and -q at w = 0 (one quaternion rotation),
// for every coordinate. They had read -pi and +pi: a table driver's two
// ends. Each reads +pi, the (-pi, pi] the spec gives.
TEST(DriverValue, HalfTurnsReadOneValueWhateverTheirEncoding) {
  const float pi = 3.14159265358979323846f;
  for (uint32_t axis = 0; axis < 3; ++axis) {
    runtime::Driver euler;
    euler.axis = axis;
    float minus[3] = {0, 0, 0}, plus[3] = {0, 0, 0};
    minus[axis] = -pi;
    plus[axis] = pi;
    EXPECT_EQ(runtime::DriverValueFromEuler(euler, minus), pi) << "Euler axis " << axis;
    EXPECT_EQ(runtime::DriverValueFromEuler(euler, plus), pi) << "Euler axis " << axis;
    float q[4] = {0, 0, 0, 0}, negated[4] = {0, 0, 0, -0.0f};
    q[axis] = 1;
    negated[axis] = -1;
    for (uint32_t read_axis = 0; read_axis < 3; ++read_axis) {
      runtime::Driver d;
      d.axis = read_axis;
      for (const auto coordinate : {runtime::DriverCoordinate::kEuler, runtime::DriverCoordinate::kTwist,
                                    runtime::DriverCoordinate::kSwingA, runtime::DriverCoordinate::kSwingB}) {
        d.coordinate = coordinate;
        const float a = runtime::DriverValueFromRelativeRotation(d, q);
        const float b = runtime::DriverValueFromRelativeRotation(d, negated);
        EXPECT_EQ(a, b) << "half turn about " << axis << ", coordinate " << uint32_t(coordinate) << " about "
                        << read_axis;
        EXPECT_GT(a, -pi + 1e-3f) << "in (-pi, pi]";
      }
    }
    // The turn's own coordinates read +pi: its Euler angle and its twist.
    runtime::Driver d;
    d.axis = axis;
    EXPECT_FLOAT_EQ(runtime::DriverValueFromRelativeRotation(d, negated), pi) << axis;
    d.coordinate = runtime::DriverCoordinate::kTwist;
    EXPECT_FLOAT_EQ(runtime::DriverValueFromRelativeRotation(d, negated), pi) << axis;
    // Swing-twist from Euler poses: +-180 degrees read as the quaternion
    // does, every coordinate (float pi is not pi: they had straddled w = 0).
    for (uint32_t read_axis = 0; read_axis < 3; ++read_axis)
      for (const auto coordinate : {runtime::DriverCoordinate::kTwist, runtime::DriverCoordinate::kSwingA,
                                    runtime::DriverCoordinate::kSwingB}) {
        runtime::Driver st;
        st.axis = read_axis;
        st.coordinate = coordinate;
        const float from_quaternion = runtime::DriverValueFromRelativeRotation(st, q);
        EXPECT_EQ(runtime::DriverValueFromEuler(st, minus), from_quaternion)
            << "-180 about " << axis << ", coordinate " << uint32_t(coordinate) << " about " << read_axis;
        EXPECT_EQ(runtime::DriverValueFromEuler(st, plus), from_quaternion)
            << "+180 about " << axis << ", coordinate " << uint32_t(coordinate) << " about " << read_axis;
      }
  }
  // A half turn whose twist axis is not its quaternion's first non-zero
  // component: 2 atan2(-0.8, 0) is -pi, read as +pi.
  runtime::Driver twist_y;
  twist_y.axis = 1;
  twist_y.coordinate = runtime::DriverCoordinate::kTwist;
  const float q[4] = {0.6f, -0.8f, 0, 0}, negated[4] = {-0.6f, 0.8f, 0, 0};
  EXPECT_EQ(runtime::DriverValueFromRelativeRotation(twist_y, q), pi);
  EXPECT_EQ(runtime::DriverValueFromRelativeRotation(twist_y, negated), pi);
  // The branch switch can make a 0 into -pi: Euler (180, 2 rad, 0) reads
  // z = +pi, as its quaternion does.
  runtime::Driver euler_z;
  euler_z.axis = 2;
  const float e[3] = {pi, 2, 0};
  float from_e[4];
  rigmath::QuatFromEulerXyz(e, from_e);
  EXPECT_NEAR(runtime::DriverValueFromEuler(euler_z, e), pi, 1e-5f);
  EXPECT_NEAR(runtime::DriverValueFromRelativeRotation(euler_z, from_e), pi, 1e-5f);
}

TEST(RigMath, AffineInverseTimesAffineIsIdentity) {
  const double t[3] = {1, -2, 3}, s[3] = {0.5, 2, 1.5}, e[3] = {0.3, -0.7, 1.1};
  double q[4], m[12], inv[12], prod[12], id[12];
  rigmath::QuatFromEulerXyz(e, q);
  rigmath::AffineFromTrs(t, q, s, m);
  ASSERT_TRUE(rigmath::AffineInverse(m, inv));
  rigmath::AffineMultiply(m, inv, prod);
  rigmath::AffineIdentity(id);
  for (int i = 0; i < 12; ++i) EXPECT_NEAR(prod[i], id[i], 1e-12);
  const double singular[12] = {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0};
  EXPECT_FALSE(rigmath::AffineInverse(singular, inv));
}

// A table driver's hat activations at hand-computed points: keys -1, 0, 2
// (radians). Between keys k_lo < a < k_hi the weights are
// ((k_hi - a) / (k_hi - k_lo), (a - k_lo) / (k_hi - k_lo)); outside, the end key.
TEST(DriverBasis, TableHatActivationsByHand) {
  const float keys[3] = {-1.0f, 0.0f, 2.0f};
  runtime::Driver table{};
  table.model = runtime::DriverModel::kTable;
  table.key_offset = 0;
  table.key_count = 3;
  struct Case {
    double angle, expected[3];
  };
  const Case cases[] = {
      {0.5, {0, 0.75, 0.25}},   // (2 - 0.5) / 2, (0.5 - 0) / 2
      {-0.25, {0.25, 0.75, 0}}, // (0 + 0.25) / 1 ... (-0.25 + 1) / 1
      {1.5, {0, 0.25, 0.75}},
      {0.0, {0, 1, 0}},
      {-1.0, {1, 0, 0}},
      {2.0, {0, 0, 1}},
      {-7.0, {1, 0, 0}},        // held at the first key
      {9.0, {0, 0, 1}},         // held at the last key
  };
  for (const Case& c : cases) {
    double a[3];
    runtime::DriverBasisActivations(table, keys, c.angle, a);
    for (int i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(a[i], c.expected[i]) << "angle " << c.angle << ", key " << i;
  }
  runtime::Driver linear{};
  double a = 0;
  runtime::DriverBasisActivations(linear, keys, 0.3, &a);
  EXPECT_DOUBLE_EQ(a, 0.3);
}

}  // namespace
}  // namespace skinffd

// Swing-twist against rotations built from known parts: q = swing * twist.
TEST(SwingTwist, PureTwistHasZeroSwing) {
  for (uint32_t axis = 0; axis < 3; ++axis)
    for (float angle : {-2.9f, -1.0f, 0.3f, 1.7f, 3.1f}) {
      float q[4] = {0, 0, 0, std::cos(angle / 2)};
      q[axis] = std::sin(angle / 2);
      float twist, swing[3];
      skinffd::runtime::SwingTwist(q, axis, &twist, swing);
      EXPECT_NEAR(twist, angle, 1e-5f) << axis;
      for (int c = 0; c < 3; ++c) EXPECT_EQ(swing[c], 0.0f) << axis << " " << c;
      // -q is the same rotation.
      const float minus[4] = {-q[0], -q[1], -q[2], -q[3]};
      skinffd::runtime::SwingTwist(minus, axis, &twist, swing);
      EXPECT_NEAR(twist, angle, 1e-5f);
    }
}

TEST(SwingTwist, RecoversTheSwingAndTwistARotationWasBuiltFrom) {
  namespace rm = skinffd::rigmath;
  const uint32_t axis = 1;  // twist about y, swing in the x-z plane
  const float twist_angle = 0.8f, swing_vector[3] = {0.5f, 0.0f, -0.9f};
  const float swing_angle = std::hypot(swing_vector[0], swing_vector[2]);
  float swing_q[4] = {0, 0, 0, std::cos(swing_angle / 2)};
  for (int c = 0; c < 3; ++c) swing_q[c] = std::sin(swing_angle / 2) * swing_vector[c] / swing_angle;
  const float twist_q[4] = {0, std::sin(twist_angle / 2), 0, std::cos(twist_angle / 2)};
  float q[4];
  rm::QuatMultiply(swing_q, twist_q, q);
  float twist, swing[3];
  skinffd::runtime::SwingTwist(q, axis, &twist, swing);
  EXPECT_NEAR(twist, twist_angle, 1e-5f);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(swing[c], swing_vector[c], 1e-5f) << c;
  // The driver coordinates name the swing's components after the twist axis.
  skinffd::runtime::Driver d;
  d.axis = axis;
  d.coordinate = skinffd::runtime::DriverCoordinate::kSwingA;  // along z
  EXPECT_NEAR(skinffd::runtime::DriverValueFromRelativeRotation(d, q), swing_vector[2], 1e-5f);
  d.coordinate = skinffd::runtime::DriverCoordinate::kSwingB;  // along x
  EXPECT_NEAR(skinffd::runtime::DriverValueFromRelativeRotation(d, q), swing_vector[0], 1e-5f);
}

// The runtime's own atan2 (driver values) against libm's in double: within
// 2 float ulps of the double result in every octant, at every scale, and
// atan2's signed zeros and half turns exactly.
TEST(RuntimeMath, Atan2IsWithinTwoUlpsOfDoubleAndKeepsTheSignedZeros) {
  using skinffd::runtime::internal::Atan2;
  std::vector<float> y, x;
  for (const double radius : {1e-30, 1e-3, 1.0, 7.5, 1e20})
    for (int i = -20000; i <= 20000; ++i) {
      const double angle = 3.14159265358979323846 * i / 20000;
      y.push_back(float(radius * std::sin(angle)));
      x.push_back(float(radius * std::cos(angle)));
    }
  for (const float tiny : {1e-20f, 1e-38f, 3e-7f}) {  // ratios far from 1 either way
    y.insert(y.end(), {tiny, -tiny, 1.0f, -1.0f, tiny, -tiny, 1.0f, -1.0f});
    x.insert(x.end(), {1.0f, 1.0f, tiny, tiny, -1.0f, -1.0f, -tiny, -tiny});
  }
  const size_t n = y.size();
  y.resize((n + 3) / 4 * 4, 0.0f);
  x.resize(y.size(), 1.0f);
  std::vector<float> out(y.size());
  Atan2(y.data(), x.data(), n, out.data());
  double worst = 0;
  size_t worst_at = 0;
  for (size_t i = 0; i < n; ++i) {
    const double exact = std::atan2(double(y[i]), double(x[i]));
    const float rounded = float(exact);
    const double ulp = double(std::nextafter(std::abs(rounded), INFINITY)) - std::abs(double(rounded));
    const double ulps = std::abs(double(out[i]) - exact) / ulp;
    if (ulps > worst) worst = ulps, worst_at = i;
  }
  EXPECT_LE(worst, 2.0) << "atan2(" << y[worst_at] << ", " << x[worst_at] << ") = " << out[worst_at];
  std::printf("[ measured ] Atan2: largest error %.2f ulp over %zu pairs\n", worst, n);

  // Zeros and axes as atan2 gives them (IEEE 754 / C Annex F).
  const float z = 0.0f, nz = -0.0f;
  const float sy[] = {z, nz, z, nz, z, nz, z, nz, 1, -1, 1, -1, 2, -2, 2, -2};
  const float sx[] = {z, z, nz, nz, 1, 1, -1, -1, z, z, nz, nz, 2, 2, -2, -2};
  float special[16];
  Atan2(sy, sx, 16, special);
  for (int i = 0; i < 16; ++i) {
    const float expect = std::atan2(sy[i], sx[i]);
    EXPECT_EQ(special[i], expect) << "atan2(" << sy[i] << ", " << sx[i] << ")";
    EXPECT_EQ(std::signbit(special[i]), std::signbit(expect)) << "atan2(" << sy[i] << ", " << sx[i] << ")";
  }
}

// Forward kinematics' sin and cos against libm's in double: within 1.5e-7
// absolute over several turns, and the angles past 8192 handed to libm.
TEST(RuntimeMath, SinCosIsWithinAFloatRoundingOfDouble) {
  using skinffd::runtime::internal::SinCos;
  std::vector<float> a;
  for (int i = -100000; i <= 100000; ++i) a.push_back(float(i) * 1e-3f);  // +-100 rad
  a.insert(a.end(), {8191.9f, -8191.9f, 8192.0f, -1e6f, 3e30f});
  const size_t n = a.size();
  a.resize((n + 3) / 4 * 4, 0.0f);
  std::vector<float> s(a.size()), c(a.size());
  SinCos(a.data(), n, s.data(), c.data());
  double worst = 0;
  for (size_t i = 0; i < n; ++i) {
    if (std::abs(a[i]) >= 8192.0f) {
      EXPECT_EQ(s[i], std::sin(a[i])) << a[i];
      EXPECT_EQ(c[i], std::cos(a[i])) << a[i];
      continue;
    }
    worst = std::max({worst, std::abs(double(s[i]) - std::sin(double(a[i]))),
                      std::abs(double(c[i]) - std::cos(double(a[i])))});
  }
  EXPECT_LE(worst, 1.5e-7);
  std::printf("[ measured ] SinCos: largest absolute error %.3g\n", worst);
}
