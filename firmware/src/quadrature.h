// x4 quadrature decoding of SPEC section 2, with a counter of missed edges.
#pragma once
#include <stdint.h>

namespace quad {

constexpr int8_t kError = 2;  // step() result for a jump of two states (a missed edge)

// Count change from the previous state to the current one; states are 2A + B (A the high bit).
int8_t step(uint8_t previous, uint8_t current);

// One encoder: feed every new state (from a pin-change interrupt); counter-clockwise is positive.
class Decoder {
 public:
  explicit Decoder(uint8_t initial_state = 0) : state_(initial_state & 3u) {}
  void update(uint8_t state);
  int32_t count() const { return count_; }
  uint16_t errors() const { return errors_; }
  uint8_t state() const { return state_; }

 private:
  uint8_t state_;
  int32_t count_ = 0;
  uint16_t errors_ = 0;
};

}  // namespace quad
