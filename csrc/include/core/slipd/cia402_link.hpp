// CiA 402 drives behind the hardware boundary: the TPDOs, heartbeats and
// EMCYs of one or two nodes decoded in C++ with the PDO mapping the Python
// side configured through canopen and handed over at start; the RPDOs
// (controlword, target torque in per mille of the rated torque) encoded for
// the wheel torques. The SYNC that makes synchronous PDOs act is not the
// link's: the network sends it after the RPDOs, once per period.
//
// Frames of these nodes that are not cyclic process data (SDO answers, NMT
// commands of another master, other nodes) go into the bounded queue for the
// supervisor, as with every DriveLink.
#pragma once

#include <cstdint>
#include <limits>

#include "slipd/drive_link.hpp"

namespace slipd {

// The objects the link acts on, by their axis-0 index (CiA 402-2; a second
// axis of a node has its objects 0x800 higher). kOther: mapped, skipped.
enum class Cia402Object : std::uint8_t {
  kOther = 0,
  kStatusword,    // 0x6041 UNSIGNED16
  kPosition,      // 0x6064 INTEGER32, position increments
  kVelocity,      // 0x606C INTEGER32, the drive's velocity unit
  kTorque,        // 0x6077 INTEGER16, per mille of rated torque
  kDcLink,        // 0x6079 UNSIGNED32, mV (a device object)
  kModeDisplay,   // 0x6061 INTEGER8
  kControlword,   // 0x6040 UNSIGNED16 (RPDO)
  kTargetTorque,  // 0x6071 INTEGER16, per mille (RPDO)
  kTorqueOffset,  // 0x60B2 INTEGER16, per mille (RPDO; sent 0)
};

// The object an index names for a node's axis (0 or 1).
Cia402Object cia402_object(std::uint16_t index, int axis);

// One mapped object: where it lies is the sum of the bit lengths before it
// (CiA 301: objects packed least significant bit first).
struct PdoEntry {
  std::uint16_t index = 0;
  std::uint8_t subindex = 0;
  std::uint8_t bits = 0;  // 1-64
  bool is_signed = false;
  Cia402Object object = Cia402Object::kOther;
};

struct PdoMap {
  static constexpr int kMaxEntries = 8;  // CiA 301: 64 bits, so at most 64 one-bit objects;
                                         // 8 covers every mapping of bytes and wider
  std::uint32_t cob_id = 0;
  int wheel = -1;  // -1: unused slot
  int n = 0;
  int bits = 0;
  PdoEntry entries[kMaxEntries];
};

// What one wheel's node last sent, in the drive's own units, with receive
// times [s] (NaN: never).
struct Cia402Raw {
  static constexpr double kNever = std::numeric_limits<double>::quiet_NaN();
  std::uint16_t statusword = 0;
  double sw_at = kNever;
  std::int64_t position_counts = 0;
  double pos_at = kNever;
  std::int64_t velocity = 0;  // 0x606C as sent
  double vel_at = kNever;
  std::int64_t torque_permille = 0;
  double tq_at = kNever;
  std::int64_t mode_display = 0;
  double mode_at = kNever;
  std::int64_t dc_link_mv = 0;
  double dc_at = kNever;
  int nmt_state = -1;  // heartbeat byte & 0x7F
  double hb_at = kNever;
  std::uint64_t boot_ups = 0;  // heartbeats with state 0 (the node reset)
  // EMCY: the latest that was not "error reset" (code 0), latched until
  // clear_emcy(); every EMCY counted.
  std::uint16_t emcy_code = 0;
  std::uint8_t emcy_register = 0;
  double emcy_at = kNever;
  std::uint64_t emcy_count = 0;
  // SYNCs since the last statusword; statuswords in a row with bit 12
  // (following) clear while operation enabled and follow_watch is on.
  std::uint32_t syncs_unanswered = 0;
  std::uint32_t not_following = 0;
  std::uint64_t malformed = 0;
};

// Units of one wheel: the wheel <-> motor scale, position increments per
// motor revolution, motor rev/s per unit of 0x606C, rated torque 0x6076
// [N m, motor side].
struct Cia402Units {
  WheelScale wheel;
  double counts_per_rev = 8192.0;
  double rev_s_per_velocity_unit = std::numeric_limits<double>::quiet_NaN();
  double rated_torque_nm = std::numeric_limits<double>::quiet_NaN();
};

class Cia402Link final : public DriveLink {
 public:
  static constexpr int kMaxTpdos = 8;
  static constexpr int kEmcyWindow = 256;  // EMCY times kept for the rate
  static constexpr std::uint32_t kCobEmcy = 0x080, kCobHeartbeat = 0x700;

  Cia402Link(int left_node, int right_node, int left_axis, int right_axis,
             const WheelScale& left, const WheelScale& right);

  // Mapping and units, handed over after the Python side configured the
  // node. Each returns nullptr, or a one-line reason nothing changed.
  const char* set_units(int wheel, double counts_per_rev, double rev_s_per_velocity_unit,
                        double rated_torque_nm);
  const char* clear_tpdos(int wheel);
  const char* add_tpdo(int wheel, std::uint32_t cob_id, const PdoEntry* entries, int n);
  const char* set_rpdo(int wheel, std::uint32_t cob_id, const PdoEntry* entries, int n);

  // The controlword the next RPDO carries and whether its target torque is
  // the commanded one (operation enabled and wanted) or 0.
  void set_command(int wheel, std::uint16_t controlword, bool enabled);
  // Count statuswords with bit 12 clear while operation enabled (CST).
  void set_follow_watch(int wheel, bool on);
  // A SYNC went out: each wheel's TPDO with the statusword should answer it.
  void note_sync();
  // Forget the SYNCs counted so far (those before the node was operational).
  void clear_sync_count(int wheel);
  // One wheel's RPDO with its command as set (a command outside the period:
  // disarm, quick stop, fault reset). False: no mapping, or a torque the
  // frame cannot carry; nothing is encoded then.
  bool encode_rpdo(int wheel, double wheel_nm, CanFrame& out);
  void clear_emcy(int wheel);
  // EMCY frames of this wheel's node within the last second before now_s.
  int emcy_rate(int wheel, double now_s) const;

  bool consume(const CanFrame& f, double now_s) override;
  void read(double now_s, WheelFeedback out[2]) const override;
  int encode_torque(double left_wheel_nm, double right_wheel_nm, CanFrame* out,
                    int cap) override;
  const WheelScale& scale(int wheel) const override { return units_[wheel].wheel; }

  const Cia402Raw& raw(int wheel) const { return raw_[wheel]; }
  const Cia402Units& units(int wheel) const { return units_[wheel]; }
  int node(int wheel) const { return node_[wheel]; }
  int axis(int wheel) const { return axis_[wheel]; }
  const PdoMap& tpdo(int k) const { return tpdo_[k]; }
  const PdoMap& rpdo(int wheel) const { return rpdo_[wheel]; }
  std::uint16_t controlword(int wheel) const { return cw_[wheel]; }
  // The per mille of the last RPDO's target torque.
  std::int64_t target_permille(int wheel) const { return permille_[wheel]; }
  // Forget everything received (a bus reopened); mappings stay.
  void reset();

 private:
  const char* check_map(int wheel, std::uint32_t cob_id, const PdoEntry* entries, int n,
                        bool receive) const;
  void take_tpdo(const PdoMap& m, const CanFrame& f, double now_s);
  // The per mille of a wheel torque as the RPDO carries it; false: not sendable.
  bool permille_of(int wheel, double wheel_nm, std::int64_t& permille) const;
  void pack_rpdo(int wheel, std::int64_t permille, CanFrame& out);

  int node_[2];
  int axis_[2];
  Cia402Units units_[2];
  Cia402Raw raw_[2];
  PdoMap tpdo_[kMaxTpdos];
  PdoMap rpdo_[2];
  std::uint16_t cw_[2] = {0, 0};
  bool enabled_[2] = {false, false};
  bool follow_watch_[2] = {false, false};
  std::int64_t permille_[2] = {0, 0};
  double emcy_times_[2][kEmcyWindow];
  int emcy_head_[2] = {0, 0};  // next slot
  int emcy_n_[2] = {0, 0};
};

}  // namespace slipd
