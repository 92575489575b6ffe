// CAN frames on a socket (FrameIo, the datagram codec) and the WIT IMU stream.
#include <arpa/inet.h>
#include <netinet/in.h>

#include <cerrno>
#include <cstring>

#include "bindings.hpp"
#include "common.hpp"
#include "slipd/frame_io.hpp"
#include "slipd/wit.hpp"

namespace py = pybind11;
using namespace slipd;
using namespace slipd::bindings;

void bind_io(py::module_& m) {
  // -- CAN frame I/O ----------------------------------------------------------
  // drain() and send() release the GIL around the system call only: the
  // frames are turned into / read from Python objects with it held.
  py::class_<FrameIo>(m, "FrameIo",
                      "Batch CAN frame receive/send on a socket descriptor (recvmmsg /\n"
                      "sendmmsg); wire 'socketcan' (struct can_frame) or 'python-can-udp'\n"
                      "(python-can udp_multicast's msgpack datagrams)")
      .def(py::init([](const std::string& wire, int rx_fd, int tx_fd, py::object dest) {
             const Wire w = parse_wire(wire);
             if (rx_fd < 0 || tx_fd < 0) throw py::value_error("descriptors must be >= 0");
             auto made = [](FrameIo* io) {
               if (!io->ok()) {
                 delete io;
                 PyErr_SetFromErrno(PyExc_OSError);
                 throw py::error_already_set();
               }
               return io;
             };
             if (dest.is_none()) return made(new FrameIo(w, rx_fd, tx_fd, nullptr, 0));
             auto t = dest.cast<py::tuple>();
             if (t.size() < 2) throw py::value_error("dest must be (host, port[, flowinfo, scope_id])");
             const auto host = t[0].cast<std::string>();
             const int port = t[1].cast<int>();
             if (port < 0 || port > 65535) throw py::value_error("dest port must be 0-65535");
             sockaddr_in v4{};
             if (inet_pton(AF_INET, host.c_str(), &v4.sin_addr) == 1) {
               v4.sin_family = AF_INET;
               v4.sin_port = htons(static_cast<std::uint16_t>(port));
               return made(new FrameIo(w, rx_fd, tx_fd, &v4, sizeof v4));
             }
             sockaddr_in6 v6{};
             if (inet_pton(AF_INET6, host.c_str(), &v6.sin6_addr) == 1) {
               v6.sin6_family = AF_INET6;
               v6.sin6_port = htons(static_cast<std::uint16_t>(port));
               if (t.size() >= 4) v6.sin6_scope_id = t[3].cast<std::uint32_t>();
               return made(new FrameIo(w, rx_fd, tx_fd, &v6, sizeof v6));
             }
             throw py::value_error("dest host is not a numeric IPv4 or IPv6 address: " + host);
           }),
           py::arg("wire"), py::arg("rx_fd"), py::arg("tx_fd"), py::arg("dest") = py::none())
      .def("drain",
           [](FrameIo& io, int max_frames) {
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
             py::list out(n);
             const CanFrame* f = io.frames();
             for (int k = 0; k < n; ++k) {
               const int len = f[k].remote ? 0 : f[k].dlc;
               out[static_cast<std::size_t>(k)] = py::make_tuple(
                   f[k].id, py::bytes(reinterpret_cast<const char*>(f[k].data), len),
                   f[k].extended, f[k].remote, f[k].error);
             }
             return out;
           },
           py::arg("max_frames") = FrameIo::kMaxBatch,
           "The frames buffered now (at most max_frames, <= 64) as (arbitration_id, data,\n"
           "is_extended_id, is_remote_frame, is_error_frame); never blocks. Bad datagrams\n"
           "are counted (bad_datagrams, last_error) and skipped. OSError if the receive\n"
           "failed.")
      .def("send",
           [](FrameIo& io, py::sequence frames, double timestamp_s) {
             const std::size_t n = py::len(frames);
             if (n > static_cast<std::size_t>(FrameIo::kMaxBatch))
               throw py::value_error("at most 64 frames per send");
             CanFrame buf[FrameIo::kMaxBatch];
             for (std::size_t k = 0; k < n; ++k) {
               auto t = frames[k].cast<py::tuple>();
               if (t.size() < 2 || t.size() > 4)
                 throw py::value_error("a frame is (arbitration_id, data[, extended, remote])");
               CanFrame& f = buf[k];
               f.extended = t.size() > 2 && t[2].cast<bool>();
               f.remote = t.size() > 3 && t[3].cast<bool>();
               const auto id = t[0].cast<long long>();
               if (id < 0 || id >= (f.extended ? 0x20000000LL : 0x800LL))
                 throw py::value_error("arbitration_id out of range");
               f.id = static_cast<std::uint32_t>(id);
               char* p = nullptr;
               Py_ssize_t len = 0;
               py::object d = t[1];
               if (PyBytes_Check(d.ptr())) {
                 PyBytes_AsStringAndSize(d.ptr(), &p, &len);
               } else if (py::isinstance<py::int_>(d) && f.remote) {
                 len = d.cast<Py_ssize_t>();  // an RTR names its requested length
               } else {
                 throw py::type_error("frame data must be bytes");
               }
               if (len < 0 || len > 8) throw py::value_error("frame data is 0-8 bytes");
               f.dlc = static_cast<std::uint8_t>(len);
               if (p != nullptr && !f.remote) std::memcpy(f.data, p, static_cast<std::size_t>(len));
             }
             int sent;
             {
               py::gil_scoped_release nogil;
               sent = io.send(buf, static_cast<int>(n), timestamp_s);
             }
             if (sent < 0) {
               errno = -sent;
               PyErr_SetFromErrno(PyExc_OSError);
               throw py::error_already_set();
             }
             return sent;
           },
           py::arg("frames"), py::arg("timestamp_s") = 0.0,
           "Send (arbitration_id, data[, extended, remote]) frames in one sendmmsg() without\n"
           "blocking; returns how many went out (fewer: the socket buffer is full).\n"
           "timestamp_s is the python-can-udp datagram's time stamp.")
      .def_property_readonly("bad_datagrams", &FrameIo::bad_datagrams)
      .def_property_readonly("fd_frames_skipped", &FrameIo::fd_frames_skipped)
      .def_property_readonly("last_error",
                             [](const FrameIo& io) { return std::string(decode_error_text(io.last_error())); })
      .def_property_readonly("wire", [](const FrameIo& io) {
        return std::string(io.wire() == Wire::SocketCan ? "socketcan" : "python-can-udp");
      });


  py::class_<WitStream>(m, "WitStream",
                        "The WIT serial stream parsed in C++ (firmware_io.imu.wit's rules and\n"
                        "counters); the latest packet of each type with its receive time")
      .def(py::init<>())
      .def("feed",
           [](WitStream& s, py::bytes data, double now_s) {
             char* p = nullptr;
             Py_ssize_t len = 0;
             PyBytes_AsStringAndSize(data.ptr(), &p, &len);
             return s.feed(reinterpret_cast<const std::uint8_t*>(p), static_cast<std::size_t>(len), now_s);
           },
           py::arg("data"), py::arg("now_s"), "Bytes read at now_s; returns packets decoded.")
      .def("reset", &WitStream::reset)
      .def("latest_yaw",
           [](const WitStream& s, double now_s) {
             double y, r, a;
             s.latest_yaw(now_s, y, r, a);
             return py::make_tuple(y, r, a);
           },
           py::arg("now_s"), "(yaw_rad, yaw_rate_rad_s, age_s of the older); (nan, nan, inf) before both.")
      .def("words",
           [](const WitStream& s, int kind) -> py::object {
             if (kind < 0 || kind >= WitStream::kKinds) throw py::value_error("kind is 0-3");
             if (!s.has(kind)) return py::none();
             const std::int16_t* w = s.words(kind);
             return py::make_tuple(int(w[0]), int(w[1]), int(w[2]), int(w[3]));
           },
           py::arg("kind"), "The latest raw words of kind 0 accel, 1 gyro, 2 angle, 3 quaternion.")
      .def("received_at",
           [](const WitStream& s, int kind) -> py::object {
             if (kind < 0 || kind >= WitStream::kKinds) throw py::value_error("kind is 0-3");
             if (!s.has(kind)) return py::none();
             return py::float_(s.received_at(kind));
           },
           py::arg("kind"))
      .def_readonly("packets", &WitStream::packets)
      .def_readonly("bad_checksums", &WitStream::bad_checksums)
      .def_readonly("dropped_bytes", &WitStream::dropped_bytes)
      .def_readonly("unknown_types", &WitStream::unknown_types)
      .def_readonly("bytes_fed", &WitStream::bytes_fed)
      .def_property_readonly("pending", &WitStream::pending);


  m.def("decode_datagram",
        [](const std::string& wire, py::bytes datagram) -> py::object {
          const Wire w = parse_wire(wire);
          const std::string s = datagram;
          CanFrame f;
          const int rc = decode_datagram(w, reinterpret_cast<const std::uint8_t*>(s.data()),
                                         s.size(), f);
          if (rc == 1) return py::none();
          if (rc < 0) throw py::value_error(decode_error_text(rc));
          return py::make_tuple(f.id, py::bytes(reinterpret_cast<const char*>(f.data),
                                                f.remote ? 0 : f.dlc),
                                f.extended, f.remote, f.error, f.dlc);
        },
        py::arg("wire"), py::arg("datagram"),
        "One datagram as (id, data, extended, remote, error, dlc); None for a CAN FD frame;\n"
        "ValueError naming what is wrong otherwise.");
  m.def("encode_datagram",
        [](const std::string& wire, std::uint32_t id, py::bytes data, bool extended, bool remote,
           bool error, int dlc, double timestamp_s) {
          const Wire w = parse_wire(wire);
          const std::string s = data;
          CanFrame f;
          f.id = id;
          f.extended = extended;
          f.remote = remote;
          f.error = error;
          const int n = dlc >= 0 ? dlc : static_cast<int>(s.size());
          if (n > 8 || s.size() > 8) throw py::value_error("frame data is 0-8 bytes");
          f.dlc = static_cast<std::uint8_t>(n);
          std::memcpy(f.data, s.data(), s.size());
          std::uint8_t out[kMaxDatagram];
          const std::size_t len = encode_datagram(w, f, timestamp_s, out, sizeof out);
          return py::bytes(reinterpret_cast<const char*>(out), len);
        },
        py::arg("wire"), py::arg("arbitration_id"), py::arg("data"), py::arg("extended") = false,
        py::arg("remote") = false, py::arg("error") = false, py::arg("dlc") = -1,
        py::arg("timestamp_s") = 0.0, "One frame as a datagram of the wire format.");
}
