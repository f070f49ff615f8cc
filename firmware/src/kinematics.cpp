#include "kinematics.h"

namespace kin {

namespace {
constexpr float kTwoPi = 6.28318530718f;
float absf(float x) { return x < 0 ? -x : x; }
}  // namespace

Wheels wheels_from_body(const Body& body, const Geometry& g) {
  const float half = g.wheel_separation_m * body.w_radps / 2.0f;
  return Wheels{(body.u_mps - half) / g.wheel_radius_m, (body.u_mps + half) / g.wheel_radius_m};
}

Body body_from_wheels(const Wheels& wheels, const Geometry& g) {
  return Body{g.wheel_radius_m * (wheels.right_radps + wheels.left_radps) / 2.0f,
              g.wheel_radius_m * (wheels.right_radps - wheels.left_radps) / g.wheel_separation_m};
}

Wheels limit_wheels(const Wheels& wheels, float max_radps) {
  const float l = absf(wheels.left_radps);
  const float r = absf(wheels.right_radps);
  const float peak = l > r ? l : r;
  if (peak <= max_radps || peak == 0.0f) return wheels;
  const float k = max_radps / peak;
  return Wheels{wheels.left_radps * k, wheels.right_radps * k};
}

float wheel_speed_radps(int32_t counts, uint32_t dt_us, int32_t counts_per_rev) {
  if (dt_us == 0 || counts_per_rev == 0) return 0.0f;
  return kTwoPi * static_cast<float>(counts) * 1e6f / (static_cast<float>(counts_per_rev) * static_cast<float>(dt_us));
}

}  // namespace kin
