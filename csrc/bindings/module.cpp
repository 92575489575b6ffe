// The module: its constants and the bindings by topic (bindings.hpp) in
// dependency order.
#include <pybind11/pybind11.h>

#include "bindings.hpp"

namespace py = pybind11;

PYBIND11_MODULE(slipd_core, m) {
  m.doc() =
      "slipd control core (C++17/Eigen): controller, plants, sensors, simulator, timer, governor";
  m.attr("__version__") = SLIPD_VERSION;

  bind_controller(m);
  bind_estimation(m);
  bind_governor(m);
  bind_timer(m);
  bind_cycle(m);
  bind_sim(m);
  bind_io(m);
  bind_drive_link(m);  // the drives' hardware boundary
  bind_rt_loop(m);     // the real-time loop (its own tests only: not yet in the daemon's path)
}
