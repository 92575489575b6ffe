// Helpers every bindings file shares: NumPy <-> the core's fixed-size types,
// error codes as Python exceptions, a field-list helper for the parameter
// structs. No control logic lives here.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <cmath>
#include <cstddef>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>

#include "slipd/config.hpp"
#include "slipd/cycle.hpp"
#include "slipd/frame_io.hpp"
#include "slipd/kinematics.hpp"

namespace slipd::bindings {

namespace py = pybind11;

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

[[noreturn]] inline void raise_check(const char* what, const Check& c) {
  std::ostringstream os;
  os << "invalid " << what << " " << c.name << "=" << c.value << ": " << c.reason;
  throw py::value_error(os.str());
}

inline Array as_array(const py::handle& obj, const char* name) {
  Array a = Array::ensure(obj);
  if (!a) throw py::value_error(std::string(name) + " must be an array of numbers");
  return a;
}

// A 1-D array of exactly n numbers, copied into out.
inline void read_vector(const py::handle& obj, const char* name, int n, double* out) {
  Array a = as_array(obj, name);
  if (a.ndim() != 1 || a.shape(0) != n) {
    std::ostringstream os;
    os << name << " must have shape (" << n << ",), got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
    os << ")";
    throw py::value_error(os.str());
  }
  for (int i = 0; i < n; ++i) out[i] = a.data()[i];
}

inline Vec2 vec2(const py::handle& o, const char* name) {
  Vec2 v;
  read_vector(o, name, 2, v.data());
  return v;
}

// Seven numbers from a list or tuple (fast path, no array), else any array-like.
inline void read_seq7(const py::handle& obj, double* out) {
  PyObject* o = obj.ptr();
  if ((PyList_Check(o) || PyTuple_Check(o)) && PySequence_Fast_GET_SIZE(o) == 7) {
    PyObject** items = PySequence_Fast_ITEMS(o);
    for (int i = 0; i < 7; ++i) {
      const double v = PyFloat_AsDouble(items[i]);
      if (v == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        throw py::value_error("ref must be 7 numbers");
      }
      out[i] = v;
    }
    return;
  }
  read_vector(obj, "ref", 7, out);
}

inline py::tuple pair_out(const std::array<double, 2>& a) { return py::make_tuple(a[0], a[1]); }

inline py::array_t<double> vec_out(const Vec2& v) {
  py::array_t<double> a(2);
  a.mutable_at(0) = v(0);
  a.mutable_at(1) = v(1);
  return a;
}

// The outer loop's output as a dict (kinematic_step, KinematicCompensator.step).
inline py::dict kinematic_dict(const KinematicOutput& k) {
  py::dict d;
  d["pose_error"] = Vec3(k.pose_error);
  d["v_c"] = k.v_c;
  d["w_c"] = k.w_c;
  d["dv_c"] = k.dv_c;
  d["dw_c"] = k.dw_c;
  d["nu_c"] = vec_out(k.nu_c);
  d["dnu_c"] = vec_out(k.dnu_c);
  return d;
}

// A 1-D array of numbers; n is its length, which every column of a table
// must share (n < 0: take this one's).
inline Array column(const py::handle& obj, const char* name, py::ssize_t& n) {
  Array a = as_array(obj, name);
  if (a.ndim() != 1) throw py::value_error(std::string(name) + " must be 1-D");
  if (n < 0) n = a.shape(0);
  if (a.shape(0) != n) {
    std::ostringstream os;
    os << name << " has " << a.shape(0) << " entries; the other columns of its table have " << n;
    throw py::value_error(os.str());
  }
  return a;
}

inline py::list column_list(const HistoryColumn* cols, std::size_t n) {
  py::list out;
  for (std::size_t i = 0; i < n; ++i)
    out.append(py::make_tuple(cols[i].name, cols[i].offset, cols[i].width));
  return out;
}

// A caller-owned output buffer: float64, C-contiguous, writable, shape
// (width,) for a row or (n, width) for a table.
inline double* out_buffer(const py::handle& obj, const char* name, py::ssize_t rows, int width) {
  if (!py::isinstance<py::array>(obj))
    throw py::type_error(std::string(name) + " must be a numpy float64 array");
  py::array a = py::reinterpret_borrow<py::array>(obj);
  if (!a.dtype().is(py::dtype::of<double>()))
    throw py::type_error(std::string(name) + " must have dtype float64");
  if (!(a.flags() & py::array::c_style))
    throw py::value_error(std::string(name) + " must be C-contiguous");
  if (!a.writeable()) throw py::value_error(std::string(name) + " must be writable");
  const bool ok = rows < 0 ? (a.ndim() == 1 && a.shape(0) == width)
                           : (a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == width);
  if (!ok) {
    std::ostringstream os;
    os << name << " must have shape (";
    if (rows >= 0) os << rows << ", ";
    os << width << (rows < 0 ? ",)" : ")") << ", got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) os << (i ? ", " : "") << a.shape(i);
    os << (a.ndim() == 1 ? ",)" : ")");
    throw py::value_error(os.str());
  }
  return static_cast<double*>(a.mutable_data());
}

// A getter that holds the object's mutex() (objects the Cycle may be using
// from a thread without the GIL).
template <class T, class R>
auto locked(R (T::*get)() const) {
  return [get](const T& o) {
    std::lock_guard<std::mutex> lock(o.mutex());
    return (o.*get)();
  };
}

// The Cycle and the Python objects it refers to (kept alive while referred to).
struct PyCycle {
  py::object controller;
  py::object estimator;
  py::object governor;
  std::unique_ptr<Cycle> cycle;
  bool release_gil = true;
};

// The wire formats of FrameIo by name, as firmware_io.frame_batch names them.
inline Wire parse_wire(const std::string& wire) {
  if (wire == "socketcan") return Wire::SocketCan;
  if (wire == "python-can-udp") return Wire::PythonCanUdp;
  throw py::value_error("wire must be 'socketcan' or 'python-can-udp', got '" + wire + "'");
}

// -- parameter structs: each field named once ---------------------------------
// A field of struct T: its Python name and its member. SLIPD_FIELD spells the
// name once, from the member itself.
template <class T, class M>
struct Field {
  const char* name;
  M T::*member;
};

#define SLIPD_FIELD(Struct, member) \
  ::slipd::bindings::Field<Struct, decltype(Struct::member)> { #member, &Struct::member }

// A default-constructible parameter struct with every listed field read-write
// under its C++ name; returns the class for any further defs.
template <class T, class... M>
py::class_<T> params_class(py::module_& m, const char* name, const char* doc,
                           const Field<T, M>&... fields) {
  py::class_<T> cls(m, name, doc);
  cls.def(py::init<>());
  (cls.def_readwrite(fields.name, fields.member), ...);
  return cls;
}

}  // namespace slipd::bindings
