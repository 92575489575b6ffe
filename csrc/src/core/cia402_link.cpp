#include "slipd/cia402_link.hpp"

#include <cmath>

namespace slipd {

namespace {

constexpr std::uint16_t kAxisOffset = 0x800;
constexpr std::uint16_t kSwStateMask = 0x006F, kSwOperationEnabled = 0x0027;
constexpr std::uint16_t kSwFollowing = 1u << 12;

std::uint64_t payload(const CanFrame& f) {
  std::uint64_t v = 0;
  for (int k = (f.dlc < 8 ? f.dlc : 8) - 1; k >= 0; --k) v = v << 8 | f.data[k];
  return v;
}

std::int64_t field(std::uint64_t v, int offset, const PdoEntry& e) {
  std::uint64_t raw = v >> offset;
  if (e.bits < 64) {
    const std::uint64_t mask = (std::uint64_t{1} << e.bits) - 1;
    raw &= mask;
    if (e.is_signed && (raw >> (e.bits - 1) & 1)) raw |= ~mask;
  }
  return static_cast<std::int64_t>(raw);
}

bool valid_wheel(int wheel) { return wheel == 0 || wheel == 1; }

}  // namespace

Cia402Object cia402_object(std::uint16_t index, int axis) {
  std::uint16_t base = index;
  if (axis == 1) {
    if (index >= 0x6000 + kAxisOffset && index < 0x7000)
      base = static_cast<std::uint16_t>(index - kAxisOffset);
    else if (index != 0x6079)  // the DC link is the node's, for either axis
      return Cia402Object::kOther;
  } else if (index >= 0x6000 + kAxisOffset && index < 0x7000) {
    return Cia402Object::kOther;
  }
  switch (base) {
    case 0x6041: return Cia402Object::kStatusword;
    case 0x6064: return Cia402Object::kPosition;
    case 0x606C: return Cia402Object::kVelocity;
    case 0x6077: return Cia402Object::kTorque;
    case 0x6079: return Cia402Object::kDcLink;
    case 0x6061: return Cia402Object::kModeDisplay;
    case 0x6040: return Cia402Object::kControlword;
    case 0x6071: return Cia402Object::kTargetTorque;
    case 0x60B2: return Cia402Object::kTorqueOffset;
    default: return Cia402Object::kOther;
  }
}

Cia402Link::Cia402Link(int left_node, int right_node, int left_axis, int right_axis,
                       const WheelScale& left, const WheelScale& right)
    : node_{left_node, right_node}, axis_{left_axis, right_axis} {
  units_[0].wheel = left;
  units_[1].wheel = right;
  for (auto& w : emcy_times_)
    for (double& t : w) t = 0.0;
}

const char* Cia402Link::set_units(int wheel, double counts_per_rev,
                                  double rev_s_per_velocity_unit, double rated_torque_nm) {
  if (!valid_wheel(wheel)) return "wheel is 0 (left) or 1 (right)";
  if (!(std::isfinite(counts_per_rev) && counts_per_rev > 0))
    return "counts_per_rev must be finite and > 0";
  // NaN: not known yet (from_drive before configuration): speeds NaN until then
  if (!(std::isnan(rev_s_per_velocity_unit) ||
        (std::isfinite(rev_s_per_velocity_unit) && rev_s_per_velocity_unit > 0)))
    return "rev_s_per_velocity_unit must be finite and > 0 (or NaN: unknown)";
  if (!(std::isnan(rated_torque_nm) || (std::isfinite(rated_torque_nm) && rated_torque_nm > 0)))
    return "rated_torque_nm must be finite and > 0 (or NaN: unknown)";
  Cia402Units& u = units_[wheel];
  u.counts_per_rev = counts_per_rev;
  u.rev_s_per_velocity_unit = rev_s_per_velocity_unit;
  u.rated_torque_nm = rated_torque_nm;
  return nullptr;
}

const char* Cia402Link::check_map(int wheel, std::uint32_t cob_id, const PdoEntry* entries,
                                  int n, bool receive) const {
  if (!valid_wheel(wheel)) return "wheel is 0 (left) or 1 (right)";
  if (cob_id < 0x081 || cob_id > 0x7FF) return "a PDO's COB-ID is 0x081-0x7FF (11 bit)";
  if (n < 1 || n > PdoMap::kMaxEntries) return "a PDO maps 1-8 objects here";
  int bits = 0;
  for (int k = 0; k < n; ++k) {
    if (entries[k].bits < 1 || entries[k].bits > 64) return "a mapped object is 1-64 bits";
    bits += entries[k].bits;
  }
  if (bits > 64) return "a PDO's mapped objects exceed 64 bits (8 bytes)";
  if (!receive) return nullptr;
  for (int w = 0; w < 2; ++w)
    if (cob_id == kCobHeartbeat + static_cast<std::uint32_t>(node_[w]) ||
        cob_id == kCobEmcy + static_cast<std::uint32_t>(node_[w]))
      return "a TPDO's COB-ID is a node's heartbeat or EMCY";
  for (const PdoMap& m : tpdo_)
    if (m.wheel >= 0 && m.cob_id == cob_id && m.wheel != wheel)
      return "another wheel's TPDO has this COB-ID";
  return nullptr;
}

const char* Cia402Link::clear_tpdos(int wheel) {
  if (!valid_wheel(wheel)) return "wheel is 0 (left) or 1 (right)";
  for (PdoMap& m : tpdo_)
    if (m.wheel == wheel) m = PdoMap{};
  return nullptr;
}

const char* Cia402Link::add_tpdo(int wheel, std::uint32_t cob_id, const PdoEntry* entries,
                                 int n) {
  if (const char* why = check_map(wheel, cob_id, entries, n, true)) return why;
  PdoMap* slot = nullptr;
  for (PdoMap& m : tpdo_)
    if (m.wheel == wheel && m.cob_id == cob_id) slot = &m;  // mapped again: replaced
  if (slot == nullptr)
    for (PdoMap& m : tpdo_)
      if (m.wheel < 0) {
        slot = &m;
        break;
      }
  if (slot == nullptr) return "the link holds 8 TPDOs at most";
  PdoMap m;
  m.cob_id = cob_id;
  m.wheel = wheel;
  m.n = n;
  for (int k = 0; k < n; ++k) {
    m.entries[k] = entries[k];
    m.entries[k].object = cia402_object(entries[k].index, axis_[wheel]);
    if (entries[k].subindex != 0) m.entries[k].object = Cia402Object::kOther;
    m.bits += entries[k].bits;
  }
  *slot = m;
  return nullptr;
}

const char* Cia402Link::set_rpdo(int wheel, std::uint32_t cob_id, const PdoEntry* entries,
                                 int n) {
  if (const char* why = check_map(wheel, cob_id, entries, n, false)) return why;
  PdoMap m;
  m.cob_id = cob_id;
  m.wheel = wheel;
  m.n = n;
  bool cw = false, tq = false;
  for (int k = 0; k < n; ++k) {
    m.entries[k] = entries[k];
    m.entries[k].object = entries[k].subindex != 0 ? Cia402Object::kOther
                                                   : cia402_object(entries[k].index, axis_[wheel]);
    cw = cw || m.entries[k].object == Cia402Object::kControlword;
    tq = tq || m.entries[k].object == Cia402Object::kTargetTorque;
    m.bits += entries[k].bits;
  }
  if (!cw || !tq) return "the RPDO must map the controlword 0x6040 and the target torque 0x6071";
  rpdo_[wheel] = m;
  return nullptr;
}

void Cia402Link::set_command(int wheel, std::uint16_t controlword, bool enabled) {
  if (!valid_wheel(wheel)) return;
  cw_[wheel] = controlword;
  enabled_[wheel] = enabled;
}

void Cia402Link::set_follow_watch(int wheel, bool on) {
  if (!valid_wheel(wheel)) return;
  follow_watch_[wheel] = on;
  if (!on) raw_[wheel].not_following = 0;
}

void Cia402Link::note_sync() {
  for (Cia402Raw& r : raw_) ++r.syncs_unanswered;
}

void Cia402Link::clear_sync_count(int wheel) {
  if (valid_wheel(wheel)) raw_[wheel].syncs_unanswered = 0;
}

void Cia402Link::clear_emcy(int wheel) {
  if (!valid_wheel(wheel)) return;
  Cia402Raw& r = raw_[wheel];
  r.emcy_code = 0;
  r.emcy_register = 0;
  r.emcy_at = Cia402Raw::kNever;
  emcy_n_[wheel] = 0;
}

int Cia402Link::emcy_rate(int wheel, double now_s) const {
  if (!valid_wheel(wheel)) return 0;
  int count = 0;
  for (int k = 0; k < emcy_n_[wheel]; ++k) {
    const int slot = (emcy_head_[wheel] - 1 - k + kEmcyWindow) % kEmcyWindow;
    if (now_s - emcy_times_[wheel][slot] > 1.0) break;
    ++count;
  }
  return count;
}

void Cia402Link::reset() {
  raw_[0] = Cia402Raw{};
  raw_[1] = Cia402Raw{};
  emcy_n_[0] = emcy_n_[1] = 0;
}

void Cia402Link::take_tpdo(const PdoMap& m, const CanFrame& f, double now_s) {
  Cia402Raw& r = raw_[m.wheel];
  const std::uint64_t v = payload(f);
  int offset = 0;
  bool sw = false;
  for (int k = 0; k < m.n; ++k) {
    const PdoEntry& e = m.entries[k];
    const std::int64_t x = field(v, offset, e);
    offset += e.bits;
    switch (e.object) {
      case Cia402Object::kStatusword:
        r.statusword = static_cast<std::uint16_t>(x);
        r.sw_at = now_s;
        sw = true;
        break;
      case Cia402Object::kPosition:
        r.position_counts = x;
        r.pos_at = now_s;
        break;
      case Cia402Object::kVelocity:
        r.velocity = x;
        r.vel_at = now_s;
        break;
      case Cia402Object::kTorque:
        r.torque_permille = x;
        r.tq_at = now_s;
        break;
      case Cia402Object::kDcLink:
        r.dc_link_mv = x;
        r.dc_at = now_s;
        break;
      case Cia402Object::kModeDisplay:
        r.mode_display = x;
        r.mode_at = now_s;
        break;
      default:
        break;
    }
  }
  if (!sw) return;
  r.syncs_unanswered = 0;
  if (follow_watch_[m.wheel] && (r.statusword & kSwStateMask) == kSwOperationEnabled)
    r.not_following = (r.statusword & kSwFollowing) ? 0 : r.not_following + 1;
  else
    r.not_following = 0;
}

bool Cia402Link::consume(const CanFrame& f, double now_s) {
  if (f.extended || f.error || f.remote) return false;
  bool mine = false;
  for (const PdoMap& m : tpdo_) {
    if (m.wheel < 0 || m.cob_id != f.id) continue;
    mine = true;
    if (f.dlc != (m.bits + 7) / 8) {  // CiA 301: a PDO of another length is not this mapping
      ++raw_[m.wheel].malformed;
      ++malformed_;
      last_malformed_cmd_ = static_cast<int>(f.id);
      return true;
    }
    take_tpdo(m, f, now_s);
  }
  // Heartbeat and EMCY are the node's: both wheels of one node take them.
  bool bad = false;
  for (int w = 0; w < 2; ++w) {
    const std::uint32_t node = static_cast<std::uint32_t>(node_[w]);
    Cia402Raw& r = raw_[w];
    if (f.id == kCobHeartbeat + node) {
      mine = true;
      if (f.dlc < 1) {
        ++r.malformed;
        bad = true;
        continue;
      }
      r.nmt_state = f.data[0] & 0x7F;
      r.hb_at = now_s;
      if (r.nmt_state == 0) ++r.boot_ups;
    } else if (f.id == kCobEmcy + node) {
      mine = true;
      if (f.dlc != 8) {  // code u16, error register u8, 5 manufacturer bytes
        ++r.malformed;
        bad = true;
        continue;
      }
      const std::uint16_t code = static_cast<std::uint16_t>(f.data[0] | f.data[1] << 8);
      ++r.emcy_count;
      emcy_times_[w][emcy_head_[w]] = now_s;
      emcy_head_[w] = (emcy_head_[w] + 1) % kEmcyWindow;
      if (emcy_n_[w] < kEmcyWindow) ++emcy_n_[w];
      if (code != 0) {  // 0x0000: error reset or no error
        r.emcy_code = code;
        r.emcy_register = f.data[2];
        r.emcy_at = now_s;
      }
    }
  }
  if (bad) {
    ++malformed_;
    last_malformed_cmd_ = static_cast<int>(f.id);
    return true;
  }
  if (mine) ++cyclic_;
  return mine;
}

void Cia402Link::read(double now_s, WheelFeedback out[2]) const {
  for (int w = 0; w < 2; ++w) {
    const Cia402Raw& r = raw_[w];
    const Cia402Units& u = units_[w];
    WheelFeedback& o = out[w];
    o = WheelFeedback{};
    const double k = u.wheel.rim_m_per_motor_rev();
    // the statusword's TPDO is the drive's sign of life for the loop; its
    // velocity is the encoder feedback
    o.hb_at_s = r.sw_at;
    o.enc_at_s = r.vel_at;
    o.err_at_s = r.emcy_at;
    o.torques_at_s = r.tq_at;
    if (!std::isnan(r.sw_at)) {
      o.axis_state = r.statusword;
      o.hb_age_s = now_s - r.sw_at;
    }
    if (!std::isnan(r.emcy_at)) {
      o.axis_error = r.emcy_code;
      o.active_errors = r.emcy_code;
    }
    if (!std::isnan(r.pos_at)) {
      o.pos_rev = static_cast<double>(r.position_counts) / u.counts_per_rev;
      o.position_m = o.pos_rev * k;
    }
    if (!std::isnan(r.vel_at)) {
      o.vel_rev_s = static_cast<double>(r.velocity) * u.rev_s_per_velocity_unit;
      o.rim_mps = o.vel_rev_s * k;
      o.enc_age_s = now_s - r.vel_at;
    }
    if (!std::isnan(r.tq_at)) {
      o.torque_estimate_motor_nm = static_cast<double>(r.torque_permille) * 1e-3 * u.rated_torque_nm;
      o.torque_estimate_nm = u.wheel.wheel_torque_nm(o.torque_estimate_motor_nm);
    }
    o.torque_target_motor_nm = last_motor_nm_[w];
  }
}

bool Cia402Link::permille_of(int wheel, double wheel_nm, std::int64_t& permille) const {
  permille = 0;
  if (rpdo_[wheel].wheel < 0) return false;  // no mapping handed over
  if (!enabled_[wheel]) return true;         // torque off: 0 whatever was asked
  const Cia402Units& u = units_[wheel];
  const double motor = u.wheel.motor_torque_nm(wheel_nm);
  if (!std::isfinite(motor)) return false;
  if (!(u.rated_torque_nm > 0)) return true;
  const double pm = std::nearbyint(motor / u.rated_torque_nm * 1000.0);  // ties to even
  int bits = 16;
  for (int k = 0; k < rpdo_[wheel].n; ++k)
    if (rpdo_[wheel].entries[k].object == Cia402Object::kTargetTorque)
      bits = rpdo_[wheel].entries[k].bits;
  const double hi = std::ldexp(1.0, bits - 1) - 1.0, lo = -std::ldexp(1.0, bits - 1);
  permille = static_cast<std::int64_t>(pm > hi ? hi : pm < lo ? lo : pm);
  return true;
}

void Cia402Link::pack_rpdo(int wheel, std::int64_t permille, CanFrame& f) {
  const PdoMap& m = rpdo_[wheel];
  std::uint64_t v = 0;
  int offset = 0;
  for (int k = 0; k < m.n; ++k) {
    const PdoEntry& e = m.entries[k];
    std::int64_t x = 0;
    if (e.object == Cia402Object::kControlword) x = cw_[wheel];
    else if (e.object == Cia402Object::kTargetTorque) x = permille;
    const std::uint64_t mask = e.bits < 64 ? (std::uint64_t{1} << e.bits) - 1 : ~std::uint64_t{0};
    v |= (static_cast<std::uint64_t>(x) & mask) << offset;
    offset += e.bits;
  }
  f = CanFrame{};
  f.id = m.cob_id;
  f.dlc = static_cast<std::uint8_t>((m.bits + 7) / 8);
  for (int k = 0; k < f.dlc; ++k) f.data[k] = static_cast<std::uint8_t>(v >> (8 * k));
  permille_[wheel] = permille;
  last_motor_nm_[wheel] =
      enabled_[wheel] ? static_cast<double>(permille) * 1e-3 * units_[wheel].rated_torque_nm : 0.0;
}

bool Cia402Link::encode_rpdo(int wheel, double wheel_nm, CanFrame& out) {
  if (!valid_wheel(wheel)) return false;
  std::int64_t permille;
  if (!permille_of(wheel, wheel_nm, permille)) return false;
  pack_rpdo(wheel, permille, out);
  return true;
}

int Cia402Link::encode_torque(double left_wheel_nm, double right_wheel_nm, CanFrame* out,
                              int cap) {
  if (cap < 2) return -1;
  const double wheel[2] = {left_wheel_nm, right_wheel_nm};
  std::int64_t permille[2];
  for (int w = 0; w < 2; ++w)
    if (!permille_of(w, wheel[w], permille[w])) return -1;
  for (int w = 0; w < 2; ++w) pack_rpdo(w, permille[w], out[w]);
  return 2;
}

}  // namespace slipd
