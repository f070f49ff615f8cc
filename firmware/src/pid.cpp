#include "pid.h"

namespace ctl {

Pid::Pid(const PidGains& gains, float ts_s, float output_limit) : gains_(gains), ts_s_(ts_s), limit_(output_limit) {}

void Pid::reset() {
  integral_ = 0.0f;
  previous_error_ = 0.0f;
  has_previous_ = false;
  saturated_ = false;
}

float Pid::step(float setpoint, float measured) {
  const float e = setpoint - measured;
  const float d = has_previous_ ? (e - previous_error_) / ts_s_ : 0.0f;
  previous_error_ = e;
  has_previous_ = true;

  const bool use_integral = gains_.ti_s > 0.0f && gains_.kc != 0.0f;
  float candidate = integral_;
  if (use_integral) {
    candidate = integral_ + ts_s_ * e;
    // bound the integral's own share of the output: |Kc I / Ti| <= limit
    const float bound = limit_ * gains_.ti_s / (gains_.kc > 0 ? gains_.kc : -gains_.kc);
    if (candidate > bound) candidate = bound;
    if (candidate < -bound) candidate = -bound;
  }
  const float i_term = use_integral ? candidate / gains_.ti_s : 0.0f;
  float out = gains_.kc * (e + i_term + gains_.td_s * d);
  saturated_ = false;
  if (out > limit_) {
    out = limit_;
    saturated_ = true;
  } else if (out < -limit_) {
    out = -limit_;
    saturated_ = true;
  }
  // conditional integration: keep the new integral unless saturated and e drives further into saturation
  const bool winding = saturated_ && ((out > 0 && e > 0) || (out < 0 && e < 0));
  if (!winding) integral_ = candidate;
  return out;
}

}  // namespace ctl
