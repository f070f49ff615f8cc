// Command watchdog: motors may run only while valid velocity commands keep arriving (SPEC 6).
#pragma once
#include <stdint.h>

#include "protocol.h"

namespace safety {

class CommandWatchdog {
 public:
  explicit CommandWatchdog(uint32_t timeout_ms) : timeout_ms_(timeout_ms) {}
  void command(uint32_t now_ms) {  // a valid velocity command arrived
    last_ms_ = now_ms;
    state_ = proto::WatchdogState::kActive;
  }
  void stop() { state_ = proto::WatchdogState::kIdle; }  // an explicit stop: idle, not tripped
  // Returns true on the call where it trips (the motors must stop now).
  bool poll(uint32_t now_ms) {
    if (state_ == proto::WatchdogState::kActive && now_ms - last_ms_ >= timeout_ms_) {
      state_ = proto::WatchdogState::kTripped;
      return true;
    }
    return false;
  }
  bool motors_enabled() const { return state_ == proto::WatchdogState::kActive; }
  proto::WatchdogState state() const { return state_; }
  void set_timeout_ms(uint32_t t) { timeout_ms_ = t; }
  uint32_t timeout_ms() const { return timeout_ms_; }

 private:
  uint32_t timeout_ms_;
  uint32_t last_ms_ = 0;
  proto::WatchdogState state_ = proto::WatchdogState::kIdle;
};

// Connection state machine: Idle (never heard) -> Connected (a valid line) -> Lost (silence) -> Connected.
// While Connected, host sequence numbers must move forward (stale or repeated lines are refused); after
// Idle or Lost any sequence number is accepted, so a restarted host resynchronizes.
class Link {
 public:
  explicit Link(uint32_t lost_after_ms) : lost_after_ms_(lost_after_ms) {}
  // Whether a valid line with this sequence number is fresh; if so, it is taken as the newest.
  bool accept(uint32_t seq, uint32_t now_ms) {
    if (state_ == proto::LinkState::kConnected) {
      const uint32_t ahead = seq - last_seq_;
      if (ahead == 0 || ahead >= 0x80000000u) return false;
    }
    last_seq_ = seq;
    last_ms_ = now_ms;
    state_ = proto::LinkState::kConnected;
    return true;
  }
  // A valid line of a protocol without sequence numbers (the thesis legacy protocol).
  void touch(uint32_t now_ms) {
    last_ms_ = now_ms;
    state_ = proto::LinkState::kConnected;
  }
  void poll(uint32_t now_ms) {
    if (state_ == proto::LinkState::kConnected && now_ms - last_ms_ >= lost_after_ms_) {
      state_ = proto::LinkState::kLost;
    }
  }
  proto::LinkState state() const { return state_; }

 private:
  uint32_t lost_after_ms_;
  uint32_t last_seq_ = 0;
  uint32_t last_ms_ = 0;
  proto::LinkState state_ = proto::LinkState::kIdle;
};

}  // namespace safety
