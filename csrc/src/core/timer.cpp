#include "slipd/timer.hpp"

#include <time.h>

#include <cerrno>
#include <cstdlib>

namespace slipd {
namespace {
constexpr std::int64_t kNsPerS = 1000000000;

timespec to_timespec(std::int64_t ns) {
  timespec ts;
  ts.tv_sec = static_cast<time_t>(ns / kNsPerS);
  ts.tv_nsec = static_cast<long>(ns % kNsPerS);
  return ts;
}

void atomic_max(std::atomic<std::int64_t>& a, std::int64_t v) {
  std::int64_t cur = a.load(std::memory_order_relaxed);
  while (v > cur && !a.compare_exchange_weak(cur, v, std::memory_order_relaxed)) {
  }
}
}  // namespace

RateTimer::RateTimer(std::int64_t period_ns, std::int64_t spin_ns)
    : period_ns_(period_ns), spin_ns_(spin_ns < 0 ? 0 : (spin_ns < period_ns ? spin_ns : period_ns)) {
  start();
}

std::int64_t RateTimer::now_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * kNsPerS + ts.tv_nsec;
}

void RateTimer::start() {
  last_wake_ns_ = 0;
  deadline_ns_ = now_ns() + period_ns_;
}

void RateTimer::record(std::array<std::atomic<std::uint32_t>, kBins>& h, std::int64_t ns) {
  std::int64_t bin = ns / 1000;
  if (bin < 0) bin = 0;
  if (bin >= kBins) bin = kBins - 1;
  h[static_cast<std::size_t>(bin)].fetch_add(1, std::memory_order_relaxed);
}

bool RateTimer::wait() {
  bool on_time = true;
  std::int64_t now = now_ns();
  if (now > deadline_ns_) {
    on_time = false;
    overruns_.fetch_add(1, std::memory_order_relaxed);
    streak_.fetch_add(1, std::memory_order_relaxed);
    const std::int64_t missed = (now - deadline_ns_) / period_ns_;
    if (missed > 0) {
      deadline_ns_ += missed * period_ns_;
      skipped_.fetch_add(static_cast<std::uint64_t>(missed), std::memory_order_relaxed);
    }
  } else {
    streak_.store(0, std::memory_order_relaxed);
    const std::int64_t wake_ns = deadline_ns_ - spin_ns_;
    if (now < wake_ns) {
      const timespec ts = to_timespec(wake_ns);
      while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
      }
    }
    now = now_ns();
    while (now < deadline_ns_) {  // the spin: clock_gettime is a vDSO call, no syscall
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
      now = now_ns();
    }
  }
  const std::int64_t latency = now - deadline_ns_;
  record(latency_hist_, latency);
  atomic_max(max_latency_ns_, latency);
  if (last_wake_ns_ != 0) {
    const std::int64_t jitter = std::llabs((now - last_wake_ns_) - period_ns_);
    record(jitter_hist_, jitter);
    atomic_max(max_jitter_ns_, jitter);
  }
  last_wake_ns_ = now;
  deadline_ns_ += period_ns_;
  cycles_.fetch_add(1, std::memory_order_relaxed);
  return on_time;
}

void RateTimer::percentiles(const std::array<std::atomic<std::uint32_t>, kBins>& h, double& p50,
                            double& p99) {
  std::uint64_t total = 0;
  for (const auto& b : h) total += b.load(std::memory_order_relaxed);
  p50 = p99 = 0.0;
  if (total == 0) return;
  const double t50 = 0.50 * static_cast<double>(total);
  const double t99 = 0.99 * static_cast<double>(total);
  std::uint64_t acc = 0;
  bool have50 = false;
  for (int i = 0; i < kBins; ++i) {
    acc += h[static_cast<std::size_t>(i)].load(std::memory_order_relaxed);
    // Report the bin's upper edge: a conservative percentile.
    if (!have50 && static_cast<double>(acc) >= t50) {
      p50 = i + 1.0;
      have50 = true;
    }
    if (static_cast<double>(acc) >= t99) {
      p99 = i + 1.0;
      return;
    }
  }
}

TimerStats RateTimer::stats() const {
  TimerStats s;
  s.cycles = cycles_.load(std::memory_order_relaxed);
  s.overruns = overruns_.load(std::memory_order_relaxed);
  s.consecutive_overruns = streak_.load(std::memory_order_relaxed);
  s.skipped_periods = skipped_.load(std::memory_order_relaxed);
  percentiles(jitter_hist_, s.period_jitter_p50_us, s.period_jitter_p99_us);
  percentiles(latency_hist_, s.latency_p50_us, s.latency_p99_us);
  s.period_jitter_max_us = static_cast<double>(max_jitter_ns_.load()) / 1000.0;
  s.latency_max_us = static_cast<double>(max_latency_ns_.load()) / 1000.0;
  return s;
}

void RateTimer::reset_stats() {
  cycles_ = 0;
  overruns_ = 0;
  streak_ = 0;
  skipped_ = 0;
  max_jitter_ns_ = 0;
  max_latency_ns_ = 0;
  for (auto& b : jitter_hist_) b.store(0, std::memory_order_relaxed);
  for (auto& b : latency_hist_) b.store(0, std::memory_order_relaxed);
  last_wake_ns_ = 0;
}

}  // namespace slipd
