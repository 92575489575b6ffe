// The absolute-deadline periodic timer and its statistics.
#include "bindings.hpp"
#include "common.hpp"
#include "slipd/timer.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

void bind_timer(py::module_& m) {
  py::class_<TimerStats>(m, "TimerStats")
      .def_readonly("cycles", &TimerStats::cycles)
      .def_readonly("overruns", &TimerStats::overruns)
      .def_readonly("consecutive_overruns", &TimerStats::consecutive_overruns)
      .def_readonly("skipped_periods", &TimerStats::skipped_periods)
      .def_readonly("period_jitter_p50_us", &TimerStats::period_jitter_p50_us)
      .def_readonly("period_jitter_p99_us", &TimerStats::period_jitter_p99_us)
      .def_readonly("period_jitter_max_us", &TimerStats::period_jitter_max_us)
      .def_readonly("latency_p50_us", &TimerStats::latency_p50_us)
      .def_readonly("latency_p99_us", &TimerStats::latency_p99_us)
      .def_readonly("latency_max_us", &TimerStats::latency_max_us);

  py::class_<RateTimer>(m, "RateTimer", "Absolute-deadline periodic timer on CLOCK_MONOTONIC")
      .def(py::init([](double period_s, double spin_s) {
             if (!(std::isfinite(period_s) && period_s >= 1e-5 && period_s <= 10.0))
               throw py::value_error("period_s must be in [1e-5, 10] s");
             if (!(std::isfinite(spin_s) && spin_s >= 0.0 && spin_s < period_s))
               throw py::value_error("spin_s must be in [0, period_s) s");
             return new RateTimer(static_cast<std::int64_t>(period_s * 1e9 + 0.5),
                                  static_cast<std::int64_t>(spin_s * 1e9 + 0.5));
           }),
           py::arg("period_s"), py::arg("spin_s") = 0.0,
           "spin_s: busy-wait the last spin_s [s] before each deadline instead of sleeping\n"
           "(removes a waking CPU's latency from the period; costs up to spin_s of CPU\n"
           "per period).")
      .def_property_readonly("period_s", [](const RateTimer& t) { return t.period_ns() * 1e-9; })
      .def_property_readonly("spin_s", [](const RateTimer& t) { return t.spin_ns() * 1e-9; })
      .def("start", &RateTimer::start)
      .def("wait", &RateTimer::wait, py::call_guard<py::gil_scoped_release>(),
           "Sleep to the next deadline with the GIL released; False on an overrun.")
      .def("stats", &RateTimer::stats)
      .def("reset_stats", &RateTimer::reset_stats)
      .def_static("now_ns", &RateTimer::now_ns);
}
