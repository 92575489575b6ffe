#include "slipd/frame_io.hpp"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/socket.h>
#include <unistd.h>

namespace slipd {

namespace {

constexpr std::uint32_t kEffFlag = 0x80000000u;  // <linux/can.h> CAN_EFF_FLAG
constexpr std::uint32_t kRtrFlag = 0x40000000u;  // CAN_RTR_FLAG
constexpr std::uint32_t kErrFlag = 0x20000000u;  // CAN_ERR_FLAG
constexpr std::size_t kCanMtu = 16;              // sizeof(struct can_frame)
constexpr std::size_t kCanFdMtu = 72;            // sizeof(struct canfd_frame)

enum : int {
  kErrTruncated = -1,
  kErrNotMap = -2,
  kErrKey = -3,
  kErrMissing = -4,
  kErrType = -5,
  kErrInvalid = -6,
  kErrLength = -7,
};

// -- msgpack, the subset python-can's pack_message produces ------------------
// Values are read into a small tagged struct; anything else (arrays, maps,
// ext types) is skipped when it is a value nobody reads (the channel) and
// refused elsewhere.
struct Value {
  enum Kind { Nil, Bool, Int, Float, Str, Bin, Other } kind = Other;
  bool b = false;
  std::int64_t i = 0;
  bool i_unsigned_big = false;  // a uint64 above INT64_MAX
  const std::uint8_t* p = nullptr;  // Str / Bin bytes
  std::size_t n = 0;
};

struct Reader {
  const std::uint8_t* p;
  const std::uint8_t* end;
  bool ok = true;

  bool need(std::size_t k) {
    if (static_cast<std::size_t>(end - p) < k) ok = false;
    return ok;
  }
  std::uint64_t be(std::size_t k) {
    if (!need(k)) return 0;
    std::uint64_t v = 0;
    for (std::size_t j = 0; j < k; ++j) v = (v << 8) | p[j];
    p += k;
    return v;
  }
  void bytes(Value& v, std::size_t n) {
    if (!need(n)) return;
    v.p = p;
    v.n = n;
    p += n;
  }
  // Skip `count` whole values (nested containers included); bounded depth.
  void skip(std::uint64_t count, int depth) {
    for (std::uint64_t k = 0; k < count && ok; ++k) {
      Value v;
      read(v, depth + 1);
    }
  }
  void read(Value& v, int depth = 0) {
    if (depth > 8 || !need(1)) {
      ok = false;
      return;
    }
    const std::uint8_t t = *p++;
    if (t <= 0x7f) { v.kind = Value::Int; v.i = t; return; }
    if (t >= 0xe0) { v.kind = Value::Int; v.i = static_cast<std::int8_t>(t); return; }
    if ((t & 0xe0) == 0xa0) { v.kind = Value::Str; bytes(v, t & 0x1f); return; }
    if ((t & 0xf0) == 0x80) { v.kind = Value::Other; skip(2u * (t & 0x0f), depth); return; }
    if ((t & 0xf0) == 0x90) { v.kind = Value::Other; skip(t & 0x0f, depth); return; }
    switch (t) {
      case 0xc0: v.kind = Value::Nil; return;
      case 0xc2: v.kind = Value::Bool; v.b = false; return;
      case 0xc3: v.kind = Value::Bool; v.b = true; return;
      case 0xc4: v.kind = Value::Bin; bytes(v, be(1)); return;
      case 0xc5: v.kind = Value::Bin; bytes(v, be(2)); return;
      case 0xc6: v.kind = Value::Bin; bytes(v, be(4)); return;
      case 0xca: v.kind = Value::Float; be(4); return;
      case 0xcb: v.kind = Value::Float; be(8); return;
      case 0xcc: v.kind = Value::Int; v.i = static_cast<std::int64_t>(be(1)); return;
      case 0xcd: v.kind = Value::Int; v.i = static_cast<std::int64_t>(be(2)); return;
      case 0xce: v.kind = Value::Int; v.i = static_cast<std::int64_t>(be(4)); return;
      case 0xcf: {
        const std::uint64_t u = be(8);
        v.kind = Value::Int;
        v.i_unsigned_big = u > 0x7fffffffffffffffull;
        v.i = static_cast<std::int64_t>(u);
        return;
      }
      case 0xd0: v.kind = Value::Int; v.i = static_cast<std::int8_t>(be(1)); return;
      case 0xd1: v.kind = Value::Int; v.i = static_cast<std::int16_t>(be(2)); return;
      case 0xd2: v.kind = Value::Int; v.i = static_cast<std::int32_t>(be(4)); return;
      case 0xd3: v.kind = Value::Int; v.i = static_cast<std::int64_t>(be(8)); return;
      case 0xd9: v.kind = Value::Str; bytes(v, be(1)); return;
      case 0xda: v.kind = Value::Str; bytes(v, be(2)); return;
      case 0xdb: v.kind = Value::Str; bytes(v, be(4)); return;
      case 0xdc: v.kind = Value::Other; skip(be(2), depth); return;
      case 0xdd: v.kind = Value::Other; skip(be(4), depth); return;
      case 0xde: v.kind = Value::Other; skip(2 * be(2), depth); return;
      case 0xdf: v.kind = Value::Other; skip(2 * be(4), depth); return;
      case 0xd4: v.kind = Value::Other; be(2); return;   // fixext 1
      case 0xd5: v.kind = Value::Other; be(3); return;   // fixext 2
      case 0xd6: v.kind = Value::Other; be(5); return;   // fixext 4
      case 0xd7: v.kind = Value::Other; be(9); return;   // fixext 8
      case 0xd8: v.kind = Value::Other; be(1); be(16); return;  // fixext 16
      case 0xc7: { const std::uint64_t n = be(1); be(1); Value s; bytes(s, n); v.kind = Value::Other; return; }
      case 0xc8: { const std::uint64_t n = be(2); be(1); Value s; bytes(s, n); v.kind = Value::Other; return; }
      case 0xc9: { const std::uint64_t n = be(4); be(1); Value s; bytes(s, n); v.kind = Value::Other; return; }
      default: ok = false; return;  // 0xc1 is never used
    }
  }
};

bool key_is(const Value& k, const char* name) {
  const std::size_t n = std::strlen(name);
  return k.kind == Value::Str && k.n == n && std::memcmp(k.p, name, n) == 0;
}

// python-can reads these with bool(): nil, booleans and integers are what a
// packer produces for them.
bool truthy(const Value& v, bool& out) {
  if (v.kind == Value::Bool) { out = v.b; return true; }
  if (v.kind == Value::Nil) { out = false; return true; }
  if (v.kind == Value::Int) { out = v.i != 0 || v.i_unsigned_big; return true; }
  return false;
}

int decode_udp(const std::uint8_t* buf, std::size_t len, CanFrame& out) {
  Reader r{buf, buf + len};
  if (!r.need(1)) return kErrTruncated;
  const std::uint8_t t = *r.p++;
  std::uint64_t entries;
  if ((t & 0xf0) == 0x80) entries = t & 0x0f;
  else if (t == 0xde) entries = r.be(2);
  else if (t == 0xdf) entries = r.be(4);
  else return kErrNotMap;
  enum { kArb, kExt, kRtr, kErr, kDlc, kData, kFd, kRequired };
  bool have[kRequired] = {};
  bool ext = false, rtr = false, err = false, fd = false, brs = false, esi = false;
  std::int64_t arb = 0, dlc = 0;
  Value data;
  for (std::uint64_t e = 0; e < entries; ++e) {
    Value k, v;
    r.read(k);
    if (!r.ok) return kErrTruncated;
    r.read(v);
    if (!r.ok) return kErrTruncated;
    bool flag = false;
    if (key_is(k, "arbitration_id")) {
      if (v.kind != Value::Int || v.i_unsigned_big) return kErrType;
      arb = v.i;
      have[kArb] = true;
    } else if (key_is(k, "dlc")) {
      if (v.kind != Value::Int || v.i_unsigned_big) return kErrType;
      dlc = v.i;
      have[kDlc] = true;
    } else if (key_is(k, "data")) {
      if (v.kind != Value::Bin) return kErrType;
      data = v;
      have[kData] = true;
    } else if (key_is(k, "is_extended_id")) {
      if (!truthy(v, ext)) return kErrType;
      have[kExt] = true;
    } else if (key_is(k, "is_remote_frame")) {
      if (!truthy(v, rtr)) return kErrType;
      have[kRtr] = true;
    } else if (key_is(k, "is_error_frame")) {
      if (!truthy(v, err)) return kErrType;
      have[kErr] = true;
    } else if (key_is(k, "is_fd")) {
      if (!truthy(v, fd)) return kErrType;
      have[kFd] = true;
    } else if (key_is(k, "bitrate_switch")) {
      if (!truthy(v, flag)) return kErrType;
      brs = flag;
    } else if (key_is(k, "error_state_indicator")) {
      if (!truthy(v, flag)) return kErrType;
      esi = flag;
    } else if (key_is(k, "timestamp") || key_is(k, "channel") ||
               key_is(k, "is_rx")) {
      // not part of the frame
    } else {
      return kErrKey;  // can.Message(**fields) would refuse it
    }
  }
  if (r.p != r.end) return kErrLength;  // trailing bytes: not one message
  for (bool h : have)
    if (!h) return kErrMissing;
  if (fd) return 1;
  const std::int64_t id_limit = ext ? 0x20000000 : 0x800;
  if (arb < 0 || arb >= id_limit || dlc < 0 || dlc > 8 || (rtr && (err || data.n)) ||
      (!rtr && static_cast<std::size_t>(dlc) != data.n) || brs || esi)
    return kErrInvalid;
  out.id = static_cast<std::uint32_t>(arb);
  out.dlc = static_cast<std::uint8_t>(dlc);
  out.extended = ext;
  out.remote = rtr;
  out.error = err;
  std::memset(out.data, 0, sizeof out.data);
  if (data.n) std::memcpy(out.data, data.p, data.n);
  return 0;
}

int decode_socketcan(const std::uint8_t* buf, std::size_t len, CanFrame& out) {
  if (len == kCanFdMtu) return 1;
  if (len != kCanMtu) return kErrLength;
  std::uint32_t can_id;
  std::memcpy(&can_id, buf, 4);  // host order, as the kernel writes it
  const std::uint8_t n = buf[4];
  if (n > 8) return kErrInvalid;
  out.extended = (can_id & kEffFlag) != 0;
  out.remote = (can_id & kRtrFlag) != 0;
  out.error = (can_id & kErrFlag) != 0;
  out.id = can_id & ((out.extended || out.error) ? 0x1FFFFFFFu : 0x7FFu);
  out.dlc = n;
  std::memset(out.data, 0, sizeof out.data);
  if (!out.remote) std::memcpy(out.data, buf + 8, n);
  return 0;
}

// -- msgpack writing (pack_message's layout) ---------------------------------
struct Writer {
  std::uint8_t* p;
  std::uint8_t* end;
  bool ok = true;
  void put(std::uint8_t b) {
    if (p < end) *p++ = b;
    else ok = false;
  }
  void str(const char* s) {
    const std::size_t n = std::strlen(s);  // every key is < 32 bytes: fixstr
    put(static_cast<std::uint8_t>(0xa0 | n));
    for (std::size_t j = 0; j < n; ++j) put(static_cast<std::uint8_t>(s[j]));
  }
  void boolean(bool b) { put(b ? 0xc3 : 0xc2); }
  void uint(std::uint32_t v) {  // msgpack-python's smallest form
    if (v <= 0x7f) {
      put(static_cast<std::uint8_t>(v));
    } else if (v <= 0xff) {
      put(0xcc); put(static_cast<std::uint8_t>(v));
    } else if (v <= 0xffff) {
      put(0xcd); put(static_cast<std::uint8_t>(v >> 8)); put(static_cast<std::uint8_t>(v));
    } else {
      put(0xce);
      for (int s = 24; s >= 0; s -= 8) put(static_cast<std::uint8_t>(v >> s));
    }
  }
  void float64(double d) {
    std::uint64_t u;
    std::memcpy(&u, &d, 8);
    put(0xcb);
    for (int s = 56; s >= 0; s -= 8) put(static_cast<std::uint8_t>(u >> s));
  }
};

std::size_t encode_udp(const CanFrame& f, double ts, std::uint8_t* out, std::size_t cap) {
  Writer w{out, out + cap};
  w.put(0x8b);  // fixmap, 11 entries, in pack_message's order
  w.str("timestamp"); w.float64(ts);
  w.str("arbitration_id"); w.uint(f.id);
  w.str("is_extended_id"); w.boolean(f.extended);
  w.str("is_remote_frame"); w.boolean(f.remote);
  w.str("is_error_frame"); w.boolean(f.error);
  w.str("channel"); w.put(0xc0);
  w.str("dlc"); w.uint(f.dlc);
  const std::uint8_t n = f.remote ? 0 : f.dlc;
  w.str("data"); w.put(0xc4); w.put(n);
  for (std::uint8_t j = 0; j < n; ++j) w.put(f.data[j]);
  w.str("is_fd"); w.boolean(false);
  w.str("bitrate_switch"); w.boolean(false);
  w.str("error_state_indicator"); w.boolean(false);
  return w.ok ? static_cast<std::size_t>(w.p - out) : 0;
}

std::size_t encode_socketcan(const CanFrame& f, std::uint8_t* out, std::size_t cap) {
  if (cap < kCanMtu) return 0;
  std::uint32_t can_id = f.id & (f.extended || f.error ? 0x1FFFFFFFu : 0x7FFu);
  if (f.extended) can_id |= kEffFlag;
  if (f.remote) can_id |= kRtrFlag;
  if (f.error) can_id |= kErrFlag;
  std::memset(out, 0, kCanMtu);
  std::memcpy(out, &can_id, 4);
  out[4] = f.dlc;
  out[7] = f.dlc;  // len8_dlc: python-can's build_can_frame writes the DLC here too
  if (!f.remote) std::memcpy(out + 8, f.data, f.dlc);
  return kCanMtu;
}

}  // namespace

int decode_datagram(Wire wire, const std::uint8_t* buf, std::size_t len, CanFrame& out) {
  return wire == Wire::SocketCan ? decode_socketcan(buf, len, out) : decode_udp(buf, len, out);
}

const char* decode_error_text(int code) {
  switch (code) {
    case 0: return "ok";
    case 1: return "CAN FD frame on a classic bus (skipped)";
    case kErrTruncated: return "truncated datagram";
    case kErrNotMap: return "datagram is not a msgpack map";
    case kErrKey: return "unknown field in datagram";
    case kErrMissing: return "datagram lacks a frame field";
    case kErrType: return "bad field types";
    case kErrInvalid: return "invalid classic frame";
    case kErrLength: return "wrong datagram length";
    default: return "receive failed";
  }
}

std::size_t encode_datagram(Wire wire, const CanFrame& f, double timestamp_s,
                            std::uint8_t* out, std::size_t cap) {
  if (f.dlc > 8) return 0;
  return wire == Wire::SocketCan ? encode_socketcan(f, out, cap)
                                 : encode_udp(f, timestamp_s, out, cap);
}

FrameIo::FrameIo(Wire wire, int rx_fd, int tx_fd, const void* dest, std::size_t dest_len)
    : wire_(wire),
      rx_fd_(fcntl(rx_fd, F_DUPFD_CLOEXEC, 0)),
      tx_fd_(tx_fd == rx_fd ? -1 : fcntl(tx_fd, F_DUPFD_CLOEXEC, 0)) {
  if (tx_fd == rx_fd) tx_fd_ = rx_fd_ >= 0 ? fcntl(rx_fd_, F_DUPFD_CLOEXEC, 0) : -1;
  if (dest != nullptr && dest_len > 0 && dest_len <= sizeof dest_) {
    std::memcpy(dest_, dest, dest_len);
    dest_len_ = dest_len;
  }
}

FrameIo::~FrameIo() {
  if (rx_fd_ >= 0) close(rx_fd_);
  if (tx_fd_ >= 0) close(tx_fd_);
}

int FrameIo::drain(int max_frames) {
  if (max_frames > kMaxBatch) max_frames = kMaxBatch;
  if (max_frames < 1) return 0;
  mmsghdr msgs[kMaxBatch];
  iovec iov[kMaxBatch];
  std::memset(msgs, 0, sizeof(mmsghdr) * static_cast<std::size_t>(max_frames));
  for (int k = 0; k < max_frames; ++k) {
    iov[k].iov_base = rx_buf_[k];
    iov[k].iov_len = kMaxDatagram;
    msgs[k].msg_hdr.msg_iov = &iov[k];
    msgs[k].msg_hdr.msg_iovlen = 1;
  }
  const int got = recvmmsg(rx_fd_, msgs, static_cast<unsigned>(max_frames), MSG_DONTWAIT,
                           nullptr);
  if (got < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
    return -errno;
  }
  int n = 0;
  for (int k = 0; k < got; ++k) {
    if (msgs[k].msg_hdr.msg_flags & MSG_TRUNC) {  // longer than any frame
      ++bad_;
      last_error_ = kErrLength;
      continue;
    }
    const int rc = decode_datagram(wire_, rx_buf_[k], msgs[k].msg_len, frames_[n]);
    if (rc == 0) {
      ++n;
    } else if (rc == 1) {
      ++fd_skipped_;
    } else {
      ++bad_;
      last_error_ = rc;
    }
  }
  return n;
}

int FrameIo::send(const CanFrame* frames, int n, double timestamp_s) {
  if (n > kMaxBatch) n = kMaxBatch;
  if (n < 1) return 0;
  mmsghdr msgs[kMaxBatch];
  iovec iov[kMaxBatch];
  std::memset(msgs, 0, sizeof(mmsghdr) * static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) {
    const std::size_t len = encode_datagram(wire_, frames[k], timestamp_s, tx_buf_[k],
                                            kMaxDatagram);
    if (len == 0) return -EINVAL;
    iov[k].iov_base = tx_buf_[k];
    iov[k].iov_len = len;
    msgs[k].msg_hdr.msg_iov = &iov[k];
    msgs[k].msg_hdr.msg_iovlen = 1;
    if (dest_len_) {
      msgs[k].msg_hdr.msg_name = dest_;
      msgs[k].msg_hdr.msg_namelen = static_cast<socklen_t>(dest_len_);
    }
  }
  const int sent = sendmmsg(tx_fd_, msgs, static_cast<unsigned>(n), MSG_DONTWAIT);
  if (sent < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
    return -errno;
  }
  return sent;
}

}  // namespace slipd
