// Fixed-rate timer on absolute deadlines (clock_nanosleep, CLOCK_MONOTONIC,
// TIMER_ABSTIME), so that sleep error never accumulates into drift. Period
// statistics live in fixed histograms: recording a cycle never allocates.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>

namespace slipd {

struct TimerStats {
  std::uint64_t cycles = 0;
  std::uint64_t overruns = 0;             // deadlines already past when wait() was called
  std::uint64_t consecutive_overruns = 0; // current streak
  std::uint64_t skipped_periods = 0;      // whole periods dropped to re-anchor
  // |actual period - nominal period| between successive wake-ups [us].
  double period_jitter_p50_us = 0, period_jitter_p99_us = 0, period_jitter_max_us = 0;
  // Wake-up lateness after the deadline [us].
  double latency_p50_us = 0, latency_p99_us = 0, latency_max_us = 0;
};

class RateTimer {
 public:
  // 1 us bins up to 20 ms; later values land in the last bin (max is exact).
  static constexpr int kBins = 20000;

  // spin_ns: the last spin_ns before each deadline are busy-waited on the
  // clock instead of slept (0 = sleep all the way). A CPU waking from idle,
  // above all a virtual one, adds 5-50 us of wake-up latency to every
  // clock_nanosleep; waking spin_ns early and spinning removes it from the
  // period, at the cost of up to spin_ns of CPU per period.
  explicit RateTimer(std::int64_t period_ns, std::int64_t spin_ns = 0);
  std::int64_t period_ns() const { return period_ns_; }
  std::int64_t spin_ns() const { return spin_ns_; }
  // Anchor the schedule: the first deadline is one period from now.
  void start();
  // Sleep to the next absolute deadline. Returns false if that deadline had
  // already passed (an overrun); the schedule then skips whole missed periods.
  bool wait();
  TimerStats stats() const;
  void reset_stats();
  static std::int64_t now_ns();

 private:
  static void record(std::array<std::atomic<std::uint32_t>, kBins>& h, std::int64_t ns);
  static void percentiles(const std::array<std::atomic<std::uint32_t>, kBins>& h,
                          double& p50, double& p99);

  std::int64_t period_ns_;
  std::int64_t spin_ns_;
  std::int64_t deadline_ns_ = 0;
  std::int64_t last_wake_ns_ = 0;
  std::atomic<std::uint64_t> cycles_{0}, overruns_{0}, streak_{0}, skipped_{0};
  std::atomic<std::int64_t> max_jitter_ns_{0}, max_latency_ns_{0};
  std::array<std::atomic<std::uint32_t>, kBins> jitter_hist_{};
  std::array<std::atomic<std::uint32_t>, kBins> latency_hist_{};
};

}  // namespace slipd
