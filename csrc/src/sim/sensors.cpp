#include "slipd/sensors.hpp"

#include <cmath>

namespace slipd {

namespace {
constexpr double kZigR = 3.442619855899;  // start of the tail
constexpr double kZigM1 = 2147483648.0;   // 2^31

double uniform01(std::mt19937_64& rng) {
  return static_cast<double>((rng() >> 11) + 1) * (1.0 / 9007199254740993.0);  // (0, 1]
}
}  // namespace

ZigguratNormal::ZigguratNormal() {
  const double vn = 9.91256303526217e-3;
  double dn = kZigR, tn = dn;
  const double q = vn / std::exp(-0.5 * dn * dn);
  kn_[0] = static_cast<std::uint32_t>((dn / q) * kZigM1);
  kn_[1] = 0;
  wn_[0] = q / kZigM1;
  wn_[127] = dn / kZigM1;
  fn_[0] = 1.0;
  fn_[127] = std::exp(-0.5 * dn * dn);
  for (int i = 126; i >= 1; --i) {
    dn = std::sqrt(-2.0 * std::log(vn / dn + std::exp(-0.5 * dn * dn)));
    kn_[static_cast<std::size_t>(i + 1)] = static_cast<std::uint32_t>((dn / tn) * kZigM1);
    tn = dn;
    fn_[static_cast<std::size_t>(i)] = std::exp(-0.5 * dn * dn);
    wn_[static_cast<std::size_t>(i)] = dn / kZigM1;
  }
}

double ZigguratNormal::operator()(std::mt19937_64& rng) const {
  const std::int64_t hz = static_cast<std::int32_t>(static_cast<std::uint32_t>(rng()));
  const int iz = static_cast<int>(hz & 127);
  const std::uint64_t mag = static_cast<std::uint64_t>(hz < 0 ? -hz : hz);
  if (mag < kn_[static_cast<std::size_t>(iz)]) return static_cast<double>(hz) * wn_[iz];
  return tail(rng, hz, iz);
}

double ZigguratNormal::tail(std::mt19937_64& rng, std::int64_t hz, int iz) const {
  for (;;) {
    const double x = static_cast<double>(hz) * wn_[static_cast<std::size_t>(iz)];
    if (iz == 0) {  // the base strip: sample the tail beyond kZigR
      double xt, y;
      do {
        xt = -std::log(uniform01(rng)) / kZigR;
        y = -std::log(uniform01(rng));
      } while (y + y < xt * xt);
      return hz > 0 ? kZigR + xt : -kZigR - xt;
    }
    const std::size_t i = static_cast<std::size_t>(iz);
    if (fn_[i] + uniform01(rng) * (fn_[i - 1] - fn_[i]) < std::exp(-0.5 * x * x)) return x;
    hz = static_cast<std::int32_t>(static_cast<std::uint32_t>(rng()));
    iz = static_cast<int>(hz & 127);
    const std::uint64_t mag = static_cast<std::uint64_t>(hz < 0 ? -hz : hz);
    if (mag < kn_[static_cast<std::size_t>(iz)]) return static_cast<double>(hz) * wn_[iz];
  }
}

SensorModel::SensorModel(const SensorParams& p) : p_(p), rng_(p.seed) {}

double SensorModel::quantise(double angle) const {
  if (p_.encoder_counts_per_rev <= 0.0) return angle;
  const double step = 2.0 * 3.14159265358979323846 / p_.encoder_counts_per_rev;
  return std::floor(angle / step) * step;
}

double SensorModel::gauss(double sigma) { return sigma > 0.0 ? sigma * normal_(rng_) : 0.0; }

void SensorModel::reset(const PlantState& truth) {
  rng_.seed(p_.seed);
  const Sample s{truth.wheel_angle, truth.wheel_omega, truth.pose, truth.body(1)};
  ring_.fill(s);
  head_ = 0;
  count_ = 0;
  last_angle_q_ = Vec2(quantise(s.angle(0)), quantise(s.angle(1)));
  speed_ = s.omega;  // a robot already moving is seen moving from the first sample
  fix_ = truth.pose.head<2>();
}

Measurement SensorModel::measure(const PlantState& truth, double dt) {
  head_ = (head_ + 1) % static_cast<int>(ring_.size());
  ring_[head_] = Sample{truth.wheel_angle, truth.wheel_omega, truth.pose, truth.body(1)};
  const int idx = (head_ - p_.delay_steps + static_cast<int>(ring_.size())) %
                  static_cast<int>(ring_.size());
  const Sample& s = ring_[idx];

  Measurement m;
  m.wheel_angle_rad = Vec2(quantise(s.angle(0)), quantise(s.angle(1)));
  if (p_.encoder_counts_per_rev > 0.0) {
    const Vec2 raw = (m.wheel_angle_rad - last_angle_q_) / dt;
    const double a = p_.speed_filter_tau_s > 0.0 ? dt / (p_.speed_filter_tau_s + dt) : 1.0;
    speed_ += a * (raw - speed_);
  } else {
    speed_ = s.omega;
  }
  last_angle_q_ = m.wheel_angle_rad;
  m.wheel_speed_radps = speed_;
  m.yaw_rad = s.pose(2) + p_.imu_yaw_bias_rad + gauss(p_.imu_yaw_noise_rad);
  m.yaw_rate_radps = s.yaw_rate + p_.imu_rate_bias_radps + gauss(p_.imu_rate_noise_radps);
  if (count_ % (p_.position_period_steps > 0 ? p_.position_period_steps : 1) == 0) {
    fix_ = s.pose.head<2>() + Vec2(gauss(p_.position_noise_m), gauss(p_.position_noise_m));
  }
  m.position_m = fix_;
  ++count_;
  return m;
}

}  // namespace slipd
