// The serial line protocol between host and robot (see firmware/README.md for the line formats).
//
// A frame is "$" BODY "*" CRC "\n": BODY is comma-separated printable ASCII, CRC is the CRC-32 (IEEE, as
// zlib.crc32) of BODY in 8 upper-case hex digits. Numbers are -?digits with up to 6 decimals, no exponent.
// Everything here works on caller-owned, bounded buffers: no heap, no Arduino header.
#pragma once
#include <stdint.h>

#include "config.h"

namespace proto {

uint32_t crc32(const char* data, uint16_t length);

// ----------------------------------------------------------------------------------------------------------
// Bytes to lines, with a bounded buffer.

enum class LineEvent : uint8_t {
  kNone,     // byte consumed, no line yet (or an empty line)
  kLine,     // a complete line is in line()/length()
  kTooLong,  // a line longer than the buffer ended: rejected whole
};

class LineAssembler {
 public:
  LineEvent feed(uint8_t byte);
  const char* line() const { return buffer_; }
  uint8_t length() const { return length_; }

 private:
  char buffer_[cfg::kLineMaxBytes + 2] = {};
  uint8_t length_ = 0;
  uint8_t filling_ = 0;
  bool overflow_ = false;
};

// ----------------------------------------------------------------------------------------------------------
// Host -> robot

enum class HostType : uint8_t { kVelocity, kStop, kPing, kSetParam };
enum class Param : uint8_t { kKc, kTi, kTd, kWatchdog };

struct HostMessage {
  HostType type;
  uint32_t seq;
  float u_mps;     // kVelocity
  float w_radps;   // kVelocity
  Param param;     // kSetParam
  float value;     // kSetParam (kc; ti, td and watchdog in seconds)
};

enum class ParseStatus : uint8_t {
  kOk,
  kMalformed,    // not a frame, unknown type, wrong field count, bad number, non-printable byte
  kBadChecksum,  // a frame whose CRC does not match its body
  kOutOfRange,   // well-formed, but a value beyond its limits
};

// Parses one line (without its newline). On kOk fills *out.
ParseStatus parse_host_line(const char* line, uint8_t length, HostMessage* out);

// A decimal number: -?D{1,7}(.D{1,6})?; returns false when the text is anything else.
bool parse_decimal(const char* text, uint8_t length, float* out);
// An unsigned decimal integer that fits 32 bits, no sign, no leading '+'.
bool parse_u32(const char* text, uint8_t length, uint32_t* out);

// ----------------------------------------------------------------------------------------------------------
// Robot -> host

struct RejectCounters {
  uint16_t bad_checksum = 0;
  uint16_t malformed = 0;
  uint16_t too_long = 0;
  uint16_t stale_seq = 0;
  uint16_t out_of_range = 0;
  uint32_t total() const {
    return static_cast<uint32_t>(bad_checksum) + malformed + too_long + stale_seq + out_of_range;
  }
};

enum class LinkState : uint8_t { kIdle = 0, kConnected = 1, kLost = 2 };
enum class WatchdogState : uint8_t { kIdle = 0, kActive = 1, kTripped = 2 };

constexpr uint8_t kFlagStallLeft = 1;
constexpr uint8_t kFlagStallRight = 2;

struct Telemetry {
  uint32_t seq;
  uint32_t time_ms;
  float wheel_l_radps;
  float wheel_r_radps;
  int32_t enc_l;
  int32_t enc_r;
  uint16_t enc_err_l;
  uint16_t enc_err_r;
  float range_m[cfg::kRangeSensorCount];  // 0 = no echo
  float metal_level;                      // 0..1
  bool metal;
  float battery_v;
  LinkState link;
  WatchdogState watchdog;
  int16_t pwm_l;
  int16_t pwm_r;
  RejectCounters rejected;
  uint32_t loop_max_us;  // longest loop() pass since boot
  uint32_t tick_max_us;  // longest control tick since boot
  uint8_t flags;
};

// Each writes one whole line with its newline into buf and returns its length, or 0 if cap is too small.
uint8_t format_telemetry(const Telemetry& t, char* buf, uint8_t cap);
uint8_t format_pong(uint32_t host_seq, uint32_t time_ms, char* buf, uint8_t cap);
uint8_t format_ack(uint32_t host_seq, uint8_t code, char* buf, uint8_t cap);

constexpr uint8_t kAckOk = 0;
constexpr uint8_t kAckOutOfRange = 2;

// Fixed-point text of a float with `decimals` digits, rounded half away from zero (for host lines too).
uint8_t format_fixed(float value, uint8_t decimals, char* buf, uint8_t cap);

// ----------------------------------------------------------------------------------------------------------
// Thesis legacy protocol (SPEC 6): "u,w\n" in; two lines "u\r\n" "w\r\n" out.

// Parses "u,w" (decimals, m/s and rad/s).
bool parse_legacy_line(const char* line, uint8_t length, float* u_mps, float* w_radps);
uint8_t format_legacy_reply(float u_mps, float w_radps, char* buf, uint8_t cap);

// ----------------------------------------------------------------------------------------------------------
// A bounded byte queue for outgoing lines: whole lines or nothing.

class TxQueue {
 public:
  bool push(const char* data, uint16_t length);  // false (and nothing queued) when it does not fit
  uint16_t pop(uint8_t* out, uint16_t max);
  uint16_t size() const { return size_; }
  uint16_t free_space() const { return cfg::kTxQueueBytes - size_; }
  uint16_t dropped_lines() const { return dropped_; }

 private:
  uint8_t data_[cfg::kTxQueueBytes] = {};
  uint16_t head_ = 0;
  uint16_t size_ = 0;
  uint16_t dropped_ = 0;
};

}  // namespace proto
