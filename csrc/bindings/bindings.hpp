// The bindings by topic: each file defines one bind_<topic>(m), called once
// from module.cpp's PYBIND11_MODULE in dependency order.
#pragma once

#include <pybind11/pybind11.h>

void bind_controller(pybind11::module_& m);
void bind_estimation(pybind11::module_& m);
void bind_governor(pybind11::module_& m);
void bind_timer(pybind11::module_& m);
void bind_cycle(pybind11::module_& m);
void bind_sim(pybind11::module_& m);
void bind_io(pybind11::module_& m);
void bind_drive_link(pybind11::module_& m);
void bind_rt_loop(pybind11::module_& m);

namespace slipd {
class Cycle;
}
// The core Cycle of a slipd_core.Cycle object (TypeError for anything else).
slipd::Cycle& cycle_of(const pybind11::handle& cycle);
