// Sensor models: encoder quantisation and speed estimation, IMU yaw and yaw
// rate with noise and bias, absolute position fixes, measurement delay.
// Seeded and reproducible; nothing allocates after construction.
#pragma once

#include <array>
#include <cstdint>
#include <random>

#include "slipd/plant.hpp"

namespace slipd {

inline constexpr int kMaxDelaySteps = 64;

// Standard normal deviates by the ziggurat method (Marsaglia & Tsang 2000,
// 128 layers): one 64-bit draw and a table look-up almost every time, where
// std::normal_distribution pays a log and a sqrt per pair.
class ZigguratNormal {
 public:
  ZigguratNormal();
  double operator()(std::mt19937_64& rng) const;

 private:
  double tail(std::mt19937_64& rng, std::int64_t hz, int iz) const;
  std::array<std::uint32_t, 128> kn_{};
  std::array<double, 128> wn_{}, fn_{};
};

struct SensorParams {
  double encoder_counts_per_rev = 163840.0;  // per wheel revolution; 0 = ideal
  double speed_filter_tau_s = 0.0;           // low-pass on the speed estimate; 0 = none
  double imu_yaw_noise_rad = 0.0;            // white noise, standard deviation
  double imu_yaw_bias_rad = 0.0;
  double imu_rate_noise_radps = 0.0;
  double imu_rate_bias_radps = 0.0;
  double position_noise_m = 0.0;             // per axis, standard deviation
  int position_period_steps = 1;             // a new fix every N control steps, held between
  int delay_steps = 0;                       // in control periods, <= kMaxDelaySteps
  std::uint64_t seed = 1;
};

struct Measurement {
  Vec2 wheel_angle_rad = Vec2::Zero();    // quantised
  Vec2 wheel_speed_radps = Vec2::Zero();  // from quantised angle differences
  double yaw_rad = 0.0;
  double yaw_rate_radps = 0.0;
  Vec2 position_m = Vec2::Zero();
};

class SensorModel {
 public:
  explicit SensorModel(const SensorParams& p);
  void reset(const PlantState& truth);
  // Sample the sensors for one control period of length dt [s].
  Measurement measure(const PlantState& truth, double dt);
  const SensorParams& params() const { return p_; }

 private:
  struct Sample {
    Vec2 angle, omega;
    Vec3 pose;
    double yaw_rate;
  };
  double quantise(double angle) const;
  double gauss(double sigma);

  SensorParams p_;
  std::mt19937_64 rng_;
  ZigguratNormal normal_;
  std::array<Sample, kMaxDelaySteps + 1> ring_{};
  int head_ = 0;
  long count_ = 0;
  Vec2 last_angle_q_ = Vec2::Zero();
  Vec2 speed_ = Vec2::Zero();
  Vec2 fix_ = Vec2::Zero();
};

}  // namespace slipd
