// The whole robot logic without hardware: bytes in, motor PWM and telemetry lines out.
// The sketch feeds it serial bytes, the clock and sampled sensors; the host tests drive it the same way.
#pragma once
#include <stdint.h>

#include "config.h"
#include "kinematics.h"
#include "pid.h"
#include "protocol.h"
#include "watchdog.h"

namespace core {

enum class Protocol : uint8_t { kFramed, kLegacy };

// What the sketch samples at each control tick.
struct TickInputs {
  uint32_t now_ms;
  uint32_t dt_us;     // time since the previous tick
  int32_t enc_raw_l;  // cumulative raw counts, counter-clockwise positive
  int32_t enc_raw_r;
  uint16_t enc_err_l;
  uint16_t enc_err_r;
  float range_m[cfg::kRangeSensorCount];
  uint16_t metal_adc;    // 0..kAdcFullScale
  uint16_t battery_adc;  // 0..kAdcFullScale, through the divider
  uint32_t loop_max_us;
  uint32_t tick_max_us;
};

class Robot {
 public:
  explicit Robot(Protocol protocol);

  // One received byte; a complete line is acted on at once (stop and ping at once, velocity at the next tick).
  void receive(uint8_t byte, uint32_t now_ms);
  // Every loop pass: the watchdog and the link timeouts. A trip zeroes the PWM immediately.
  void poll(uint32_t now_ms);
  // Every control period: measured speeds, PID, PWM, and one telemetry (or legacy) report queued.
  void tick(const TickInputs& in);

  int16_t pwm_left() const { return pwm_l_; }
  int16_t pwm_right() const { return pwm_r_; }
  proto::TxQueue& tx() { return tx_; }
  const proto::RejectCounters& rejected() const { return rejected_; }
  uint16_t legacy_rejected() const { return legacy_rejected_; }
  kin::Wheels target() const { return target_; }
  kin::Wheels measured() const { return measured_; }
  proto::WatchdogState watchdog_state() const { return watchdog_.state(); }
  proto::LinkState link_state() const { return link_.state(); }
  uint32_t watchdog_ms() const { return watchdog_.timeout_ms(); }
  ctl::PidGains gains() const { return pid_l_.gains(); }
  uint8_t flags() const { return flags_; }
  uint32_t telemetry_seq() const { return seq_; }

 private:
  void handle_line(const char* line, uint8_t length, uint32_t now_ms);
  void handle_framed(const char* line, uint8_t length, uint32_t now_ms);
  void handle_legacy(const char* line, uint8_t length, uint32_t now_ms);
  void set_velocity(float u_mps, float w_radps, uint32_t now_ms);
  void halt();
  void apply_param(proto::Param p, float value);
  void queue(const char* buf, uint8_t n);

  Protocol protocol_;
  proto::LineAssembler lines_;
  proto::TxQueue tx_;
  proto::RejectCounters rejected_;
  uint16_t legacy_rejected_ = 0;
  safety::CommandWatchdog watchdog_;
  safety::Link link_;
  ctl::Pid pid_l_;
  ctl::Pid pid_r_;
  kin::Geometry geometry_;
  kin::Wheels target_{0, 0};
  kin::Wheels measured_{0, 0};
  int16_t pwm_l_ = 0;
  int16_t pwm_r_ = 0;
  int32_t prev_raw_l_ = 0;
  int32_t prev_raw_r_ = 0;
  int32_t enc_l_ = 0;
  int32_t enc_r_ = 0;
  bool have_prev_ = false;
  uint8_t stall_ticks_l_ = 0;
  uint8_t stall_ticks_r_ = 0;
  uint8_t flags_ = 0;
  uint32_t seq_ = 0;
};

}  // namespace core
