#include "slipd/sensors.hpp"

#include <cmath>

namespace slipd {

SensorModel::SensorModel(const SensorParams& p) : p_(p), rng_(p.seed) {}

double SensorModel::quantise(double angle) const {
  if (p_.encoder_counts_per_rev <= 0.0) return angle;
  const double step = 2.0 * 3.14159265358979323846 / p_.encoder_counts_per_rev;
  return std::floor(angle / step) * step;
}

double SensorModel::gauss(double sigma) { return sigma > 0.0 ? sigma * normal_(rng_) : 0.0; }

void SensorModel::reset(const PlantState& truth) {
  rng_.seed(p_.seed);
  normal_.reset();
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
