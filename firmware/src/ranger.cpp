#include "ranger.h"

namespace rng {

float echo_to_range_m(uint32_t width_us) {
  const float r = static_cast<float>(width_us) * 1e-6f * cfg::kSoundSpeedMps / 2.0f;
  if (r < cfg::kRangeMinM || r > cfg::kRangeMaxM) return 0.0f;
  return r;
}

uint32_t range_to_echo_us(float range_m) {
  return static_cast<uint32_t>(2.0f * range_m / cfg::kSoundSpeedMps * 1e6f + 0.5f);
}

int8_t RoundRobin::due(uint32_t now_us) {
  if (started_ && now_us - slot_start_us_ < cfg::kRangeSlotUs) return -1;
  if (started_) finish_slot();
  started_ = true;
  slot_start_us_ = now_us;
  rose_ = false;
  fell_ = false;
  active_ = static_cast<uint8_t>((active_ + 1) % cfg::kRangeSensorCount);
  return static_cast<int8_t>(active_);
}

void RoundRobin::edge(bool level, uint32_t now_us) {
  if (level) {
    rise_us_ = now_us;
    rose_ = true;
    fell_ = false;
  } else if (rose_ && !fell_) {
    width_us_ = now_us - rise_us_;
    fell_ = true;
  }
}

void RoundRobin::finish_slot() {
  range_m_[active_] = (rose_ && fell_) ? echo_to_range_m(width_us_) : 0.0f;
}

}  // namespace rng
