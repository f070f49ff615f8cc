#include "quadrature.h"

namespace quad {

namespace {
// Indexed by (previous << 2) | current.
const int8_t kTable[16] = {
    /* 00-> */ 0, +1, -1, kError,
    /* 01-> */ -1, 0, kError, +1,
    /* 10-> */ +1, kError, 0, -1,
    /* 11-> */ kError, -1, +1, 0,
};
}  // namespace

int8_t step(uint8_t previous, uint8_t current) {
  return kTable[((previous & 3u) << 2) | (current & 3u)];
}

void Decoder::update(uint8_t state) {
  state &= 3u;
  const int8_t d = step(state_, state);
  if (d == kError) {
    if (errors_ != UINT16_MAX) ++errors_;
  } else {
    count_ += d;
  }
  state_ = state;
}

}  // namespace quad
