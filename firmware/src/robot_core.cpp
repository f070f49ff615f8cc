#include "robot_core.h"

namespace core {

namespace {

const ctl::PidGains kDefaultGains{cfg::kPidKc, cfg::kPidTiS, cfg::kPidTdS};

float absf(float x) { return x < 0 ? -x : x; }

float to_pct(float radps) { return radps * cfg::kPercent / cfg::kMaxWheelSpeedRadps; }

// Output % to PWM, past the dead zone: 0 % -> 0, otherwise kPwmDeadZone + |pct| of the remaining span.
int16_t pct_to_pwm(float pct) {
  const float mag = absf(pct);
  if (mag < cfg::kPwmMinOutputPct) return 0;
  const float span = static_cast<float>(cfg::kPwmMax - cfg::kPwmDeadZone);
  const float v = cfg::kPwmDeadZone + mag * span / cfg::kPercent;
  int32_t p = static_cast<int32_t>(v + 0.5f);
  if (pct < 0) p = -p;
  if (p > cfg::kPwmMax) p = cfg::kPwmMax;
  if (p < -cfg::kPwmMax) p = -cfg::kPwmMax;
  return static_cast<int16_t>(p);
}

bool stalled(int16_t pwm, float measured_radps) {
  const float pwm_pct = absf(static_cast<float>(pwm)) * cfg::kPercent / cfg::kPwmMax;
  return pwm_pct >= cfg::kStallPwmPct && absf(to_pct(measured_radps)) < cfg::kStallSpeedPct;
}

}  // namespace

Robot::Robot(Protocol protocol)
    : protocol_(protocol),
      watchdog_(cfg::kWatchdogDefaultMs),
      link_(cfg::kLinkLostMs),
      pid_l_(kDefaultGains, cfg::kControlPeriodS, cfg::kPidOutputLimitPct),
      pid_r_(kDefaultGains, cfg::kControlPeriodS, cfg::kPidOutputLimitPct),
      geometry_{cfg::kWheelRadiusM, cfg::kWheelSeparationM} {}

void Robot::receive(uint8_t byte, uint32_t now_ms) {
  switch (lines_.feed(byte)) {
    case proto::LineEvent::kLine:
      handle_line(lines_.line(), lines_.length(), now_ms);
      break;
    case proto::LineEvent::kTooLong:
      if (protocol_ == Protocol::kLegacy) {
        ++legacy_rejected_;
      } else if (rejected_.too_long != UINT16_MAX) {
        ++rejected_.too_long;
      }
      break;
    case proto::LineEvent::kNone:
      break;
  }
}

void Robot::handle_line(const char* line, uint8_t length, uint32_t now_ms) {
  if (protocol_ == Protocol::kLegacy) {
    handle_legacy(line, length, now_ms);
  } else {
    handle_framed(line, length, now_ms);
  }
}

void Robot::handle_framed(const char* line, uint8_t length, uint32_t now_ms) {
  proto::HostMessage m;
  const proto::ParseStatus status = proto::parse_host_line(line, length, &m);
  uint16_t* counter = nullptr;
  switch (status) {
    case proto::ParseStatus::kOk:
      break;
    case proto::ParseStatus::kMalformed:
      counter = &rejected_.malformed;
      break;
    case proto::ParseStatus::kBadChecksum:
      counter = &rejected_.bad_checksum;
      break;
    case proto::ParseStatus::kOutOfRange:
      counter = &rejected_.out_of_range;
      break;
  }
  if (counter == nullptr && !link_.accept(m.seq, now_ms)) counter = &rejected_.stale_seq;
  if (counter != nullptr) {
    if (*counter != UINT16_MAX) ++*counter;
    return;
  }
  char buf[cfg::kTxLineMaxBytes];
  switch (m.type) {
    case proto::HostType::kVelocity:
      set_velocity(m.u_mps, m.w_radps, now_ms);
      break;
    case proto::HostType::kStop:
      watchdog_.stop();
      halt();
      break;
    case proto::HostType::kPing:
      queue(buf, proto::format_pong(m.seq, now_ms, buf, sizeof buf));
      break;
    case proto::HostType::kSetParam:
      apply_param(m.param, m.value);
      queue(buf, proto::format_ack(m.seq, proto::kAckOk, buf, sizeof buf));
      break;
  }
}

void Robot::handle_legacy(const char* line, uint8_t length, uint32_t now_ms) {
  float u = 0;
  float w = 0;
  if (!proto::parse_legacy_line(line, length, &u, &w)) {
    if (legacy_rejected_ != UINT16_MAX) ++legacy_rejected_;
    return;
  }
  link_.touch(now_ms);
  set_velocity(u, w, now_ms);
}

void Robot::set_velocity(float u_mps, float w_radps, uint32_t now_ms) {
  const kin::Wheels wheels = kin::wheels_from_body(kin::Body{u_mps, w_radps}, geometry_);
  target_ = kin::limit_wheels(wheels, cfg::kMaxWheelSpeedRadps);
  watchdog_.command(now_ms);
}

void Robot::halt() {
  target_ = kin::Wheels{0, 0};
  pwm_l_ = 0;
  pwm_r_ = 0;
  pid_l_.reset();
  pid_r_.reset();
}

void Robot::apply_param(proto::Param p, float value) {
  ctl::PidGains g = pid_l_.gains();
  switch (p) {
    case proto::Param::kKc:
      g.kc = value;
      break;
    case proto::Param::kTi:
      g.ti_s = value;
      break;
    case proto::Param::kTd:
      g.td_s = value;
      break;
    case proto::Param::kWatchdog:
      watchdog_.set_timeout_ms(static_cast<uint32_t>(value * 1000.0f + 0.5f));
      return;
  }
  pid_l_.set_gains(g);
  pid_r_.set_gains(g);
}

void Robot::poll(uint32_t now_ms) {
  link_.poll(now_ms);
  if (watchdog_.poll(now_ms)) halt();
}

void Robot::queue(const char* buf, uint8_t n) {
  if (n > 0) tx_.push(buf, n);
}

void Robot::tick(const TickInputs& in) {
  poll(in.now_ms);
  int32_t dl = 0;
  int32_t dr = 0;
  if (have_prev_) {
    dl = cfg::kEncoderSignLeft * (in.enc_raw_l - prev_raw_l_);
    dr = cfg::kEncoderSignRight * (in.enc_raw_r - prev_raw_r_);
  }
  prev_raw_l_ = in.enc_raw_l;
  prev_raw_r_ = in.enc_raw_r;
  have_prev_ = true;
  enc_l_ += dl;
  enc_r_ += dr;
  measured_.left_radps = kin::wheel_speed_radps(dl, in.dt_us, cfg::kEncoderCountsPerRev);
  measured_.right_radps = kin::wheel_speed_radps(dr, in.dt_us, cfg::kEncoderCountsPerRev);

  if (watchdog_.motors_enabled() && (target_.left_radps != 0.0f || target_.right_radps != 0.0f)) {
    pwm_l_ = pct_to_pwm(pid_l_.step(to_pct(target_.left_radps), to_pct(measured_.left_radps)));
    pwm_r_ = pct_to_pwm(pid_r_.step(to_pct(target_.right_radps), to_pct(measured_.right_radps)));
  } else {
    halt();
  }
  stall_ticks_l_ = stalled(pwm_l_, measured_.left_radps) ? (stall_ticks_l_ < 255 ? stall_ticks_l_ + 1 : 255) : 0;
  stall_ticks_r_ = stalled(pwm_r_, measured_.right_radps) ? (stall_ticks_r_ < 255 ? stall_ticks_r_ + 1 : 255) : 0;
  flags_ = static_cast<uint8_t>((stall_ticks_l_ >= cfg::kStallTicks ? proto::kFlagStallLeft : 0) |
                                (stall_ticks_r_ >= cfg::kStallTicks ? proto::kFlagStallRight : 0));

  char buf[cfg::kTxLineMaxBytes];
  if (protocol_ == Protocol::kLegacy) {
    const kin::Body body = kin::body_from_wheels(measured_, geometry_);
    queue(buf, proto::format_legacy_reply(body.u_mps, body.w_radps, buf, sizeof buf));
    ++seq_;
    return;
  }
  proto::Telemetry t{};
  t.seq = seq_++;
  t.time_ms = in.now_ms;
  t.wheel_l_radps = measured_.left_radps;
  t.wheel_r_radps = measured_.right_radps;
  t.enc_l = enc_l_;
  t.enc_r = enc_r_;
  t.enc_err_l = in.enc_err_l;
  t.enc_err_r = in.enc_err_r;
  for (uint8_t i = 0; i < cfg::kRangeSensorCount; ++i) t.range_m[i] = in.range_m[i];
  t.metal_level = static_cast<float>(in.metal_adc) / cfg::kAdcFullScale;
  t.metal = t.metal_level >= cfg::kMetalThreshold;
  t.battery_v = static_cast<float>(in.battery_adc) / cfg::kAdcFullScale * cfg::kAdcRefV * cfg::kBatteryDividerRatio;
  t.link = link_.state();
  t.watchdog = watchdog_.state();
  t.pwm_l = pwm_l_;
  t.pwm_r = pwm_r_;
  t.rejected = rejected_;
  t.loop_max_us = in.loop_max_us;
  t.tick_max_us = in.tick_max_us;
  t.flags = flags_;
  queue(buf, proto::format_telemetry(t, buf, sizeof buf));
}

}  // namespace core
