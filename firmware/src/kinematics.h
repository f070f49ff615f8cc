// Wheel speeds, body speeds and their limits (SPEC section 2).
#pragma once
#include <stdint.h>

namespace kin {

struct Geometry {
  float wheel_radius_m;
  float wheel_separation_m;
};

struct Wheels {
  float left_radps;
  float right_radps;
};

struct Body {
  float u_mps;
  float w_radps;
};

// wR = (u + d w / 2) / R, wL = (u - d w / 2) / R.
Wheels wheels_from_body(const Body& body, const Geometry& g);
// u = R (wR + wL) / 2, w = R (wR - wL) / d.
Body body_from_wheels(const Wheels& wheels, const Geometry& g);
// Scale both wheels together so neither exceeds max_radps (the path's curvature is kept).
Wheels limit_wheels(const Wheels& wheels, float max_radps);
// Wheel speed in rad/s from counts seen in dt_us microseconds: w = 2 pi n / (cpr dt); 0 when dt_us is 0.
float wheel_speed_radps(int32_t counts, uint32_t dt_us, int32_t counts_per_rev);

}  // namespace kin
