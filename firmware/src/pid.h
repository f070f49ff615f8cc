// Discrete wheel PID of SPEC section 2 (standard form), with anti-windup and an output clamp.
// Works in normalized units: speed in % of the maximum wheel speed, output in % of full PWM.
#pragma once

namespace ctl {

struct PidGains {
  float kc;    // proportional gain (% out per % error)
  float ti_s;  // integral time; 0 disables the integral
  float td_s;  // derivative time
};

class Pid {
 public:
  Pid(const PidGains& gains, float ts_s, float output_limit);
  // One sample: I += ts e; D = (e - e_prev) / ts; out = Kc (e + I / Ti + Td D), clamped to +-limit.
  // Anti-windup by conditional integration: the integral does not grow while it would push the output
  // further into saturation, and its own share of the output is bounded by the limit.
  float step(float setpoint, float measured);
  void reset();
  void set_gains(const PidGains& gains) { gains_ = gains; reset(); }
  const PidGains& gains() const { return gains_; }
  float integral() const { return integral_; }
  bool saturated() const { return saturated_; }

 private:
  PidGains gains_;
  float ts_s_;
  float limit_;
  float integral_ = 0.0f;
  float previous_error_ = 0.0f;
  bool has_previous_ = false;
  bool saturated_ = false;
};

}  // namespace ctl
