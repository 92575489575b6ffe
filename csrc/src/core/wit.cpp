#include "slipd/wit.hpp"

#include <cmath>

namespace slipd {

namespace {

constexpr std::uint8_t kHeader = 0x55;
// 180 deg / 32768 and 2000 deg/s / 32768, in rad: the device's scales
constexpr double kAngleRad = 180.0 / 32768.0 * (M_PI / 180.0);
constexpr double kGyroRadS = 2000.0 / 32768.0 * (M_PI / 180.0);

int kind_of(std::uint8_t type) {
  switch (type) {
    case 0x51: return WitStream::kAccel;
    case 0x52: return WitStream::kGyro;
    case 0x53: return WitStream::kAngle;
    case 0x59: return WitStream::kQuaternion;
    default: return -1;
  }
}

}  // namespace

bool WitStream::take(const std::uint8_t* p, double now_s) {
  // p: 11 bytes starting with the header and a type in range
  unsigned sum = 0;
  for (int i = 0; i < 10; ++i) sum += p[i];
  if ((sum & 0xFF) != p[10]) {
    ++bad_checksums;
    ++dropped_bytes;
    return false;
  }
  const int kind = kind_of(p[1]);
  if (kind < 0) {
    ++unknown_types;
    return true;
  }
  for (int w = 0; w < 4; ++w)
    words_[kind][w] = static_cast<std::int16_t>(static_cast<std::uint16_t>(p[2 + 2 * w]) |
                                                static_cast<std::uint16_t>(p[3 + 2 * w]) << 8);
  at_[kind] = now_s;
  ++packets;
  return true;
}

int WitStream::feed(const std::uint8_t* data, std::size_t n, double now_s) {
  bytes_fed += n;
  const std::uint64_t before = packets;
  // The stream is the held-back tail followed by data; a position below
  // tail_len_ is in the tail. A packet that straddles both is copied whole.
  const std::size_t total = static_cast<std::size_t>(tail_len_) + n;
  auto at = [&](std::size_t i) -> std::uint8_t {
    return i < static_cast<std::size_t>(tail_len_) ? tail_[i] : data[i - tail_len_];
  };
  std::size_t pos = 0;
  while (pos < total) {
    if (at(pos) != kHeader) {
      ++dropped_bytes;
      ++pos;
      continue;
    }
    if (total - pos < 2) break;  // header at the very end: wait for the type
    const std::uint8_t type = at(pos + 1);
    if (type < 0x50 || type > 0x5F) {
      ++dropped_bytes;
      ++pos;
      continue;
    }
    if (total - pos < static_cast<std::size_t>(kPacketLen)) break;  // torn: keep it
    std::uint8_t pkt[kPacketLen];
    const std::uint8_t* p;
    if (pos >= static_cast<std::size_t>(tail_len_)) {
      p = data + (pos - tail_len_);
    } else {
      for (int i = 0; i < kPacketLen; ++i) pkt[i] = at(pos + i);
      p = pkt;
    }
    if (take(p, now_s)) {
      pos += kPacketLen;
    } else {
      ++pos;
    }
  }
  // keep what is left (< 11 bytes: a header and what followed it)
  std::uint8_t keep[kPacketLen];
  const int left = static_cast<int>(total - pos);
  for (int i = 0; i < left; ++i) keep[i] = at(pos + i);
  for (int i = 0; i < left; ++i) tail_[i] = keep[i];
  tail_len_ = left;
  return static_cast<int>(packets - before);
}

void WitStream::reset() {
  dropped_bytes += static_cast<std::uint64_t>(tail_len_);
  tail_len_ = 0;
}

void WitStream::latest_yaw(double now_s, double& yaw_rad, double& rate_rad_s,
                           double& age_s) const {
  if (!has(kAngle) || !has(kGyro)) {
    yaw_rad = rate_rad_s = std::numeric_limits<double>::quiet_NaN();
    age_s = std::numeric_limits<double>::infinity();
    return;
  }
  yaw_rad = words_[kAngle][2] * kAngleRad;
  rate_rad_s = words_[kGyro][2] * kGyroRadS;
  const double oldest = at_[kAngle] < at_[kGyro] ? at_[kAngle] : at_[kGyro];
  age_s = now_s - oldest;
}

}  // namespace slipd
