// The drives' hardware boundary (DriveLink: OdriveLink, Cia402Link): frames
// in and out as tuples, feedback rows as NumPy, errors as exceptions.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <string>

#include "slipd/cia402_link.hpp"
#include "slipd/drive_link.hpp"
#include "slipd/frame_io.hpp"

namespace py = pybind11;
using namespace slipd;

namespace {

// A frame tuple (arbitration_id, data, extended, remote, error) as a CanFrame.
CanFrame frame_from(std::uint32_t id, const py::bytes& data, bool extended, bool remote,
                    bool error) {
  CanFrame f;
  char* p = nullptr;
  Py_ssize_t len = 0;
  PyBytes_AsStringAndSize(data.ptr(), &p, &len);
  if (len < 0 || len > 8) throw py::value_error("frame data is 0-8 bytes");
  f.id = id;
  f.extended = extended;
  f.remote = remote;
  f.error = error;
  f.dlc = static_cast<std::uint8_t>(len);
  if (p != nullptr) std::memcpy(f.data, p, static_cast<std::size_t>(len));
  return f;
}

// The columns of OdriveLink.read's (2, FEEDBACK_WIDTH) row, in order.
const char* const kFeedbackColumns[] = {
    "position_m", "rim_mps", "torque_estimate_nm", "axis_state", "axis_error",
    "procedure_result", "trajectory_done", "active_errors", "disarm_reason", "hb_at_s",
    "enc_at_s", "err_at_s", "torques_at_s", "hb_age_s", "enc_age_s", "pos_rev", "vel_rev_s",
    "torque_target_motor_nm", "torque_estimate_motor_nm"};
constexpr int kFeedbackWidth = sizeof kFeedbackColumns / sizeof kFeedbackColumns[0];

void feedback_row(const WheelFeedback& f, double* r) {
  const double v[kFeedbackWidth] = {
      f.position_m, f.rim_mps, f.torque_estimate_nm, double(f.axis_state), double(f.axis_error),
      double(f.procedure_result), f.trajectory_done ? 1.0 : 0.0, double(f.active_errors),
      double(f.disarm_reason), f.hb_at_s, f.enc_at_s, f.err_at_s, f.torques_at_s, f.hb_age_s,
      f.enc_age_s, f.pos_rev, f.vel_rev_s, f.torque_target_motor_nm, f.torque_estimate_motor_nm};
  std::memcpy(r, v, sizeof v);
}

WheelScale scale_from(const py::tuple& t) {
  if (t.size() != 3) throw py::value_error("a wheel scale is (direction, gear_ratio, wheel_radius_m)");
  WheelScale s;
  s.direction = t[0].cast<int>();
  s.gear_ratio = t[1].cast<double>();
  s.wheel_radius_m = t[2].cast<double>();
  if (!s.valid())
    throw py::value_error("wheel scale needs direction +1/-1, finite gear_ratio > 0 and "
                          "wheel_radius_m > 0");
  return s;
}


// The methods every link has, bound on each link's class.
template <class L>
void bind_common(py::class_<L>& c) {
  c
      .def("drain",
           [](L& link, FrameIo& io, double now_s, int max_frames) {
             if (max_frames < 1 || max_frames > FrameIo::kMaxBatch)
               throw py::value_error("max_frames is 1-64");
             int n;
             {
               py::gil_scoped_release nogil;
               n = io.drain(max_frames);
             }
             if (n < 0) {
               errno = -n;
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             // with the GIL held: a Python reader of the link sees whole updates
             const CanFrame* f = io.frames();
             for (int k = 0; k < n; ++k) link.feed(f[k], now_s);
             return n;
           },
           py::arg("io"), py::arg("now_s"), py::arg("max_frames") = FrameIo::kMaxBatch,
           "Receive what io holds now (one recvmmsg): cyclic frames kept, the rest\n"
           "queued (take_frames). Returns frames received; OSError if the receive failed.")
      .def("consume",
           [](L& link, std::uint32_t id, py::bytes data, bool extended, bool remote,
              bool error, double now_s) {
             return link.consume(frame_from(id, data, extended, remote, error), now_s);
           },
           py::arg("arbitration_id"), py::arg("data"), py::arg("extended"), py::arg("remote"),
           py::arg("error"), py::arg("now_s"),
           "One frame received elsewhere (a bus without a descriptor): True if it was\n"
           "cyclic feedback of these axes (kept, or counted as malformed and dropped).")
      .def("feed",
           [](L& link, std::uint32_t id, py::bytes data, bool extended, bool remote,
              bool error, double now_s) {
             link.feed(frame_from(id, data, extended, remote, error), now_s);
           },
           py::arg("arbitration_id"), py::arg("data"), py::arg("extended"), py::arg("remote"),
           py::arg("error"), py::arg("now_s"),
           "As drain() does with each frame: cyclic feedback kept, the rest queued.")
      .def("read",
           [](const L& link, double now_s, py::array_t<double> out) {
             if (out.ndim() != 2 || out.shape(0) != 2 || out.shape(1) != kFeedbackWidth ||
                 !(out.flags() & py::array::c_style))
               throw py::value_error("out must be a C-contiguous (2, FEEDBACK_WIDTH) float64 array");
             WheelFeedback fb[2];
             link.read(now_s, fb);
             double* r = out.mutable_data();
             feedback_row(fb[0], r);
             feedback_row(fb[1], r + kFeedbackWidth);
           },
           py::arg("now_s"), py::arg("out"),
           "Both wheels' feedback as of now_s into out (FEEDBACK_COLUMNS).")
      .def("write",
           [](L& link, FrameIo& io, double left_nm, double right_nm, double ts) {
             int n;
             {
               py::gil_scoped_release nogil;
               n = link.write(io, left_nm, right_nm, ts);
             }
             if (n == -1)
               throw py::value_error("wheel torque not sendable (not finite or beyond float32)");
             if (n < -1) {
               errno = -(n + 1);
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             return n;
           },
           py::arg("io"), py::arg("left_wheel_nm"), py::arg("right_wheel_nm"),
           py::arg("timestamp_s") = 0.0,
           "Both wheels' Set_Input_Torque in one sendmmsg; returns frames sent (fewer: the\n"
           "socket buffer is full). ValueError for a torque no frame can carry.")
      .def("torque_frames",
           [](L& link, double left_nm, double right_nm) {
             CanFrame out[2];
             if (link.encode_torque(left_nm, right_nm, out, 2) != 2)
               throw py::value_error("wheel torque not sendable (not finite or beyond float32)");
             py::list l;
             for (const CanFrame& f : out)
               l.append(py::make_tuple(f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.dlc)));
             return l;
           },
           py::arg("left_wheel_nm"), py::arg("right_wheel_nm"),
           "The two Set_Input_Torque frames (arbitration_id, data) for these wheel torques\n"
           "(for a bus without a descriptor).")
      .def("take_frames",
           [](L& link, int max_frames) {
             py::list out;
             TimedFrame t;
             for (int k = 0; k < max_frames && link.queue().pop(t); ++k) {
               const CanFrame& f = t.frame;
               out.append(py::make_tuple(
                   f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.remote ? 0 : f.dlc),
                   f.extended, f.remote, f.error, t.at_s));
             }
             return out;
           },
           py::arg("max_frames") = FrameQueue::kCapacity,
           "The queued non-cyclic frames, oldest first, as (arbitration_id, data, extended,\n"
           "remote, error, received_at_s).")
      .def("scale",
           [](const L& link, int wheel) {
             if (wheel != 0 && wheel != 1) throw py::value_error("wheel is 0 (left) or 1 (right)");
             const WheelScale& s = link.scale(wheel);
             return py::make_tuple(s.direction, s.gear_ratio, s.wheel_radius_m);
           },
           py::arg("wheel"))
      .def("take_error_frames",
           [](L& link) {
             py::list out;
             TimedFrame t;
             while (link.error_queue().pop(t)) {
               const CanFrame& f = t.frame;
               out.append(py::make_tuple(
                   f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.remote ? 0 : f.dlc),
                   f.extended, f.remote, f.error, t.at_s));
             }
             return out;
           },
           "The error frames received, oldest first, as take_frames gives frames (they are\n"
           "kept apart: the bus's health is judged in the period that receives them).")
      .def_property_readonly("error_queued", [](L& l) { return l.error_queue().size(); })
      .def_property_readonly("queued", [](L& l) { return l.queue().size(); })
      .def_property_readonly("queue_dropped", [](L& l) { return l.queue().dropped(); })
      .def_property_readonly("last_motor_torque_nm",
                             [](const L& l) {
                               return py::make_tuple(l.last_motor_torque_nm(0), l.last_motor_torque_nm(1));
                             })
      .def_property_readonly("cyclic_frames", &L::cyclic_frames)
      .def_property_readonly("malformed_frames", &L::malformed_frames)
      .def_property_readonly("last_malformed_cmd", &L::last_malformed_cmd);
}

// (index, subindex, bits, signed) tuples as PdoEntry; at most kMaxEntries.
int entries_from(const py::sequence& seq, PdoEntry* out) {
  const auto n = py::len(seq);
  if (n < 1 || n > PdoMap::kMaxEntries) throw py::value_error("a PDO maps 1-8 objects here");
  int k = 0;
  for (const py::handle& h : seq) {
    const auto t = h.cast<py::tuple>();
    if (t.size() != 4)
      throw py::value_error("a mapped object is (index, subindex, bit_length, signed)");
    const int index = t[0].cast<int>(), sub = t[1].cast<int>(), bits = t[2].cast<int>();
    if (index < 0 || index > 0xFFFF || sub < 0 || sub > 0xFF)
      throw py::value_error("object index is 0-0xFFFF and subindex 0-0xFF");
    if (bits < 1 || bits > 64) throw py::value_error("a mapped object is 1-64 bits");
    out[k].index = static_cast<std::uint16_t>(index);
    out[k].subindex = static_cast<std::uint8_t>(sub);
    out[k].bits = static_cast<std::uint8_t>(bits);
    out[k].is_signed = t[3].cast<bool>();
    ++k;
  }
  return k;
}

void check(const char* why) {
  if (why != nullptr) throw py::value_error(why);
}

int wheel_arg(int wheel) {
  if (wheel != 0 && wheel != 1) throw py::value_error("wheel is 0 (left) or 1 (right)");
  return wheel;
}

const char* object_name(Cia402Object o) {
  switch (o) {
    case Cia402Object::kStatusword: return "statusword";
    case Cia402Object::kPosition: return "position";
    case Cia402Object::kVelocity: return "velocity";
    case Cia402Object::kTorque: return "torque";
    case Cia402Object::kDcLink: return "dc_link";
    case Cia402Object::kModeDisplay: return "mode_display";
    case Cia402Object::kControlword: return "controlword";
    case Cia402Object::kTargetTorque: return "target_torque";
    case Cia402Object::kTorqueOffset: return "torque_offset";
    default: return "other";
  }
}

py::tuple map_tuple(const PdoMap& m) {
  py::list entries;
  for (int k = 0; k < m.n; ++k) {
    const PdoEntry& e = m.entries[k];
    entries.append(py::make_tuple(e.index, e.subindex, e.bits, e.is_signed, object_name(e.object)));
  }
  return py::make_tuple(m.wheel, m.cob_id, py::tuple(entries));
}

py::object at_or_none(double t) { return std::isnan(t) ? py::object(py::none()) : py::float_(t); }

void bind_cia402(py::module_& m) {
  py::class_<Cia402Link> c(m, "Cia402Link",
                           "Two CiA 402 axes (one or two nodes) as one hardware boundary: their\n"
                           "TPDOs (decoded with the mapping handed over), heartbeats and EMCYs\n"
                           "kept in C++, feedback in SI units at the wheel, wheel torques encoded\n"
                           "as each axis's RPDO (controlword, target torque in per mille of the\n"
                           "rated torque); every other frame queued for the supervisor");
  c.def(py::init([](int left_node, int right_node, int left_axis, int right_axis, py::tuple left,
                    py::tuple right) {
          if (left_node < 1 || left_node > 127 || right_node < 1 || right_node > 127)
            throw py::value_error("CANopen node ids are 1-127");
          if ((left_axis != 0 && left_axis != 1) || (right_axis != 0 && right_axis != 1))
            throw py::value_error("a CiA 402 axis is 0 or 1");
          if (left_node == right_node && left_axis == right_axis)
            throw py::value_error("the two wheels need two axes (two nodes, or a node's axes 0 and 1)");
          return new Cia402Link(left_node, right_node, left_axis, right_axis, scale_from(left),
                                scale_from(right));
        }),
        py::arg("left_node"), py::arg("right_node"), py::arg("left_axis"), py::arg("right_axis"),
        py::arg("left_scale"), py::arg("right_scale"),
        "Scales are (direction, gear_ratio, wheel_radius_m) per wheel.");
  bind_common(c);
  c.def("set_units",
        [](Cia402Link& l, int wheel, double counts_per_rev, double rev_s_per_velocity_unit,
           double rated_torque_nm) {
          check(l.set_units(wheel_arg(wheel), counts_per_rev, rev_s_per_velocity_unit,
                            rated_torque_nm));
        },
        py::arg("wheel"), py::arg("counts_per_rev"), py::arg("rev_s_per_velocity_unit"),
        py::arg("rated_torque_nm"),
        "Position increments per motor revolution, motor rev/s per unit of 0x606C and the\n"
        "rated torque 0x6076 [N m] (NaN: not known yet). ValueError changes nothing.")
      .def("clear_tpdos", [](Cia402Link& l, int wheel) { check(l.clear_tpdos(wheel_arg(wheel))); },
           py::arg("wheel"))
      .def("add_tpdo",
           [](Cia402Link& l, int wheel, std::uint32_t cob_id, py::sequence entries) {
             PdoEntry e[PdoMap::kMaxEntries];
             const int n = entries_from(entries, e);
             check(l.add_tpdo(wheel_arg(wheel), cob_id, e, n));
           },
           py::arg("wheel"), py::arg("cob_id"), py::arg("entries"),
           "A TPDO of this wheel's node: COB-ID and its mapped objects in order, each\n"
           "(index, subindex, bit_length, signed). ValueError changes nothing.")
      .def("set_rpdo",
           [](Cia402Link& l, int wheel, std::uint32_t cob_id, py::sequence entries) {
             PdoEntry e[PdoMap::kMaxEntries];
             const int n = entries_from(entries, e);
             check(l.set_rpdo(wheel_arg(wheel), cob_id, e, n));
           },
           py::arg("wheel"), py::arg("cob_id"), py::arg("entries"),
           "The RPDO this wheel's torque goes out in (it must map 0x6040 and 0x6071).")
      .def("tpdos",
           [](const Cia402Link& l) {
             py::list out;
             for (int k = 0; k < Cia402Link::kMaxTpdos; ++k)
               if (l.tpdo(k).wheel >= 0) out.append(map_tuple(l.tpdo(k)));
             return out;
           },
           "The TPDOs held: (wheel, cob_id, ((index, subindex, bits, signed, object), ...)).")
      .def("rpdo", [](const Cia402Link& l, int wheel) { return map_tuple(l.rpdo(wheel_arg(wheel))); },
           py::arg("wheel"))
      .def("set_commands",
           [](Cia402Link& l, int left_cw, bool left_enabled, int right_cw, bool right_enabled) {
             if (left_cw < 0 || left_cw > 0xFFFF || right_cw < 0 || right_cw > 0xFFFF)
               throw py::value_error("a controlword is 0-0xFFFF");
             l.set_command(0, static_cast<std::uint16_t>(left_cw), left_enabled);
             l.set_command(1, static_cast<std::uint16_t>(right_cw), right_enabled);
           },
           py::arg("left_controlword"), py::arg("left_enabled"), py::arg("right_controlword"),
           py::arg("right_enabled"),
           "What the next RPDOs carry: each controlword, and whether its target torque is the\n"
           "commanded one (True) or 0.")
      .def("set_follow_watch",
           [](Cia402Link& l, int wheel, bool on) { l.set_follow_watch(wheel_arg(wheel), on); },
           py::arg("wheel"), py::arg("on"))
      .def("set_command",
           [](Cia402Link& l, int wheel, int cw, bool enabled) {
             if (cw < 0 || cw > 0xFFFF) throw py::value_error("a controlword is 0-0xFFFF");
             l.set_command(wheel_arg(wheel), static_cast<std::uint16_t>(cw), enabled);
           },
           py::arg("wheel"), py::arg("controlword"), py::arg("enabled"))
      .def("rpdo_frame",
           [](Cia402Link& l, int wheel, double wheel_nm) {
             CanFrame f;
             if (!l.encode_rpdo(wheel_arg(wheel), wheel_nm, f))
               throw py::value_error("no RPDO mapping for this wheel, or a torque that is not finite");
             return py::make_tuple(f.id, py::bytes(reinterpret_cast<const char*>(f.data), f.dlc));
           },
           py::arg("wheel"), py::arg("wheel_nm"),
           "One wheel's RPDO (arbitration_id, data) with its command as set.")
      .def("clear_sync_count", [](Cia402Link& l, int wheel) { l.clear_sync_count(wheel_arg(wheel)); },
           py::arg("wheel"))
      .def("note_sync", &Cia402Link::note_sync, "A SYNC went out (each statusword TPDO answers it).")
      .def("clear_emcy", [](Cia402Link& l, int wheel) { l.clear_emcy(wheel_arg(wheel)); },
           py::arg("wheel"))
      .def("emcy_rate",
           [](const Cia402Link& l, int wheel, double now_s) {
             return l.emcy_rate(wheel_arg(wheel), now_s);
           },
           py::arg("wheel"), py::arg("now_s"), "EMCY frames of the wheel's node within 1 s.")
      .def("statusword",
           [](const Cia402Link& l, int wheel) {
             const Cia402Raw& r = l.raw(wheel_arg(wheel));
             return py::make_tuple(r.statusword, at_or_none(r.sw_at));
           },
           py::arg("wheel"), "(statusword, received_at_s or None).")
      .def("raw",
           [](const Cia402Link& l, int wheel) {
             const Cia402Raw& r = l.raw(wheel_arg(wheel));
             py::dict d;
             d["statusword"] = r.statusword;
             d["sw_at"] = at_or_none(r.sw_at);
             d["position_counts"] = r.position_counts;
             d["pos_at"] = at_or_none(r.pos_at);
             d["velocity"] = r.velocity;
             d["vel_at"] = at_or_none(r.vel_at);
             d["torque_permille"] = r.torque_permille;
             d["tq_at"] = at_or_none(r.tq_at);
             d["mode_display"] = r.mode_display;
             d["mode_at"] = at_or_none(r.mode_at);
             d["dc_link_mv"] = r.dc_link_mv;
             d["dc_at"] = at_or_none(r.dc_at);
             d["nmt_state"] = r.nmt_state;
             d["hb_at"] = at_or_none(r.hb_at);
             d["boot_ups"] = r.boot_ups;
             d["emcy_code"] = r.emcy_code;
             d["emcy_register"] = r.emcy_register;
             d["emcy_at"] = at_or_none(r.emcy_at);
             d["emcy_count"] = r.emcy_count;
             d["syncs_unanswered"] = r.syncs_unanswered;
             d["not_following"] = r.not_following;
             d["malformed"] = r.malformed;
             return d;
           },
           py::arg("wheel"),
           "What the wheel's node last sent, in its own units, with receive times [s].")
      .def("reset", &Cia402Link::reset, "Forget every frame received (mappings stay).")
      .def_property_readonly("nodes", [](const Cia402Link& l) { return py::make_tuple(l.node(0), l.node(1)); })
      .def_property_readonly("axes", [](const Cia402Link& l) { return py::make_tuple(l.axis(0), l.axis(1)); })
      .def_property_readonly("controlwords",
                             [](const Cia402Link& l) { return py::make_tuple(l.controlword(0), l.controlword(1)); })
      .def_property_readonly("target_permille", [](const Cia402Link& l) {
        return py::make_tuple(l.target_permille(0), l.target_permille(1));
      });
}

}  // namespace

void bind_drive_link(py::module_& m) {
  {
    py::list cols;
    for (const char* c : kFeedbackColumns) cols.append(c);
    m.attr("FEEDBACK_COLUMNS") = py::tuple(cols);
    m.attr("FEEDBACK_WIDTH") = kFeedbackWidth;
  }
  py::class_<OdriveLink> odrive(m, "OdriveLink",
                         "Two ODrive axes (CAN Simple 0.6) as one hardware boundary: cyclic\n"
                         "frames (heartbeat, encoder estimates, Get_Error, Get_Torques) kept in\n"
                         "C++, feedback in SI units at the wheel, wheel torques encoded as\n"
                         "Set_Input_Torque; every other frame queued for the supervisor");
  odrive
      .def(py::init([](int left_node, int right_node, py::tuple left, py::tuple right) {
             if (left_node < 0 || left_node > 0x3F || right_node < 0 || right_node > 0x3F)
               throw py::value_error("node ids are 0-63");
             if (left_node == right_node)
               throw py::value_error("the two wheels need two ODrive nodes");
             return new OdriveLink(left_node, right_node, scale_from(left), scale_from(right));
           }),
           py::arg("left_node"), py::arg("right_node"), py::arg("left_scale"),
           py::arg("right_scale"),
           "Scales are (direction, gear_ratio, wheel_radius_m) per wheel.");
  bind_common(odrive);
  odrive.def("reset", &OdriveLink::reset, "Forget every frame received.")
      .def_property_readonly("nodes", [](const OdriveLink& l) { return py::make_tuple(l.node(0), l.node(1)); });

  bind_cia402(m);
}
