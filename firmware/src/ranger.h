// HC-SR04 echo timing without blocking: one sensor fired per slot; its echo edges are timestamped by an
// interrupt and turned into a range when the slot ends.
#pragma once
#include <stdint.h>

#include "config.h"

namespace rng {

// Echo width to range in metres: r = c t / 2; 0 (no echo) outside the sensor's range.
float echo_to_range_m(uint32_t width_us);
// The echo width a sensor produces for a range (the harness's model; the inverse of echo_to_range_m).
uint32_t range_to_echo_us(float range_m);

class RoundRobin {
 public:
  // The sensor to fire now, or -1. Call every loop; a slot lasts cfg::kRangeSlotUs.
  int8_t due(uint32_t now_us);
  // Echo edge of the active sensor (from the pin-change interrupt).
  void edge(bool level, uint32_t now_us);
  float range_m(uint8_t i) const { return range_m_[i]; }
  uint8_t active() const { return active_; }

 private:
  void finish_slot();
  float range_m_[cfg::kRangeSensorCount] = {};
  uint32_t slot_start_us_ = 0;
  uint32_t rise_us_ = 0;
  uint32_t width_us_ = 0;
  bool started_ = false;
  bool rose_ = false;
  bool fell_ = false;
  uint8_t active_ = cfg::kRangeSensorCount - 1;
};

}  // namespace rng
