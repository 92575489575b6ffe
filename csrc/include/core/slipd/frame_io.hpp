// CAN frame I/O on a socket descriptor: many frames per system call, decoded
// and encoded in C++.
//
// The control loop drains every frame the drives sent since the last period
// and sends two torque frames each period. Done in Python, every frame is a
// system call, an exception for the empty read that ends a drain, a message
// unpack and a handful of objects (60 us a period for ~1.2 frames on the
// bench machine, 48 us for the two sends). Here a drain is one recvmmsg()
// for up to kMaxBatch datagrams and a send is one sendmmsg(), with fixed
// storage and no allocation.
//
// Two wire formats, both datagrams on a descriptor the caller owns:
//  * SocketCan: a CAN_RAW socket's `struct can_frame` (<linux/can.h>, 16
//    bytes: can_id with the EFF/RTR/ERR flag bits, len, pad, res, len8_dlc,
//    data[8]). What a robot's can0 gives.
//  * PythonCanUdp: python-can's udp_multicast interface, one msgpack map per
//    datagram (can.interfaces.udp_multicast.utils.pack_message: timestamp,
//    arbitration_id, is_extended_id, is_remote_frame, is_error_frame,
//    channel, dlc, data, is_fd, bitrate_switch, error_state_indicator). The
//    hardware-in-the-loop bus between processes.
// A datagram that is not a valid classic frame is counted and skipped (the
// frames behind it are good); CAN FD frames are skipped as python-can skips
// them on a classic bus.
#pragma once

#include <cstddef>
#include <cstdint>

namespace slipd {

enum class Wire : int { SocketCan = 0, PythonCanUdp = 1 };

// One classic CAN frame.
struct CanFrame {
  std::uint32_t id = 0;     // 11 or 29 bit identifier, no flag bits
  std::uint8_t dlc = 0;     // payload length 0-8 (the requested length for an RTR)
  bool extended = false;
  bool remote = false;
  bool error = false;       // an error frame (id = the error class bits)
  std::uint8_t data[8] = {0, 0, 0, 0, 0, 0, 0, 0};
};

// Decode one datagram. 0: a classic frame in `out`; 1: a CAN FD frame
// (skipped); < 0: not a valid frame (see decode_error_text).
int decode_datagram(Wire wire, const std::uint8_t* buf, std::size_t len, CanFrame& out);
const char* decode_error_text(int code);

// Encode one frame; returns its length, 0 if `cap` is too small. The
// PythonCanUdp form is python-can's pack_message for the same frame (channel
// nil, not FD) with `timestamp_s` as its time stamp.
std::size_t encode_datagram(Wire wire, const CanFrame& f, double timestamp_s,
                            std::uint8_t* out, std::size_t cap);

// Longest datagram either wire format produces for a classic frame.
constexpr std::size_t kMaxDatagram = 256;

class FrameIo {
 public:
  static constexpr int kMaxBatch = 64;

  // rx_fd and tx_fd may be the same (SocketCAN) or differ (udp_multicast:
  // the bus's receiving socket and its own non-blocking sending socket).
  // dest (a sockaddr of dest_len bytes, at most 128) is where sendmmsg()
  // sends; dest_len 0 sends on a connected socket (SocketCAN).
  //
  // The descriptors are duplicated (close-on-exec) and the duplicates closed
  // by the destructor: closing the bus does not leave this object reading or
  // writing a descriptor number that the process has since reused.
  FrameIo(Wire wire, int rx_fd, int tx_fd, const void* dest, std::size_t dest_len);
  ~FrameIo();
  FrameIo(const FrameIo&) = delete;
  FrameIo& operator=(const FrameIo&) = delete;
  bool ok() const { return rx_fd_ >= 0 && tx_fd_ >= 0; }

  Wire wire() const { return wire_; }

  // Receive the datagrams buffered now, at most max_frames (<= kMaxBatch),
  // without blocking; decoded frames land in frames()[0 .. return). Bad
  // datagrams are counted (bad_datagrams(), last_error()), FD frames skipped.
  // Returns -errno if the receive itself failed (nothing received).
  int drain(int max_frames);
  const CanFrame* frames() const { return frames_; }

  // Send n frames (n <= kMaxBatch) in one sendmmsg(), without blocking.
  // Returns how many went out (a short count: the socket buffer was full),
  // or -errno.
  int send(const CanFrame* frames, int n, double timestamp_s);

  std::uint64_t bad_datagrams() const { return bad_; }
  std::uint64_t fd_frames_skipped() const { return fd_skipped_; }
  int last_error() const { return last_error_; }

 private:
  Wire wire_;
  int rx_fd_, tx_fd_;
  std::uint8_t dest_[128] = {};
  std::size_t dest_len_ = 0;
  std::uint64_t bad_ = 0, fd_skipped_ = 0;
  int last_error_ = 0;
  CanFrame frames_[kMaxBatch];
  std::uint8_t rx_buf_[kMaxBatch][kMaxDatagram];
  std::uint8_t tx_buf_[kMaxBatch][kMaxDatagram];
};

}  // namespace slipd
