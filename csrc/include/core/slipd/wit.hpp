// The WIT standard serial protocol (WitMotion WT901 / HWT905) as a stream:
// 11-byte packets 0x55, type, four int16 little-endian words, checksum (low
// byte of the sum of the first 10 bytes). Same resynchronisation rule and
// counters as firmware_io.imu.wit.WitParser (a candidate is 0x55 and a type
// byte in 0x50..0x5F; a failed checksum costs its 0x55 byte only; at most 10
// bytes held back between feeds), held to it by a differential test.
//
// Keeps the latest packet of each decoded type (accel 0x51, gyro 0x52,
// angle 0x53, quaternion 0x59) with its receive time; fixed storage, never
// allocates, never fails on any input.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>

namespace slipd {

class WitStream {
 public:
  enum Kind : int { kAccel = 0, kGyro = 1, kAngle = 2, kQuaternion = 3, kKinds = 4 };
  static constexpr int kPacketLen = 11;

  // The bytes read at now_s; returns the packets decoded from them.
  int feed(const std::uint8_t* data, std::size_t n, double now_s);
  // Forget a partial packet (a reconnect): its bytes count as dropped.
  void reset();

  // (yaw [rad], yaw rate [rad/s], age of the older of the two [s]); NaN, NaN,
  // inf before both angle and gyro packets arrived.
  void latest_yaw(double now_s, double& yaw_rad, double& rate_rad_s, double& age_s) const;
  bool has(int kind) const { return at_[kind] == at_[kind]; }
  const std::int16_t* words(int kind) const { return words_[kind]; }
  double received_at(int kind) const { return at_[kind]; }

  std::uint64_t packets = 0, bad_checksums = 0, dropped_bytes = 0, unknown_types = 0,
                bytes_fed = 0;
  int pending() const { return tail_len_; }

 private:
  bool take(const std::uint8_t* p, double now_s);
  std::uint8_t tail_[kPacketLen] = {};
  int tail_len_ = 0;
  std::int16_t words_[kKinds][4] = {};
  double at_[kKinds] = {std::numeric_limits<double>::quiet_NaN(),
                        std::numeric_limits<double>::quiet_NaN(),
                        std::numeric_limits<double>::quiet_NaN(),
                        std::numeric_limits<double>::quiet_NaN()};
};

}  // namespace slipd
