#include "protocol.h"

namespace proto {

namespace {

// Nibble-wise CRC-32 (reflected polynomial 0xEDB88320): 16 entries instead of 256, same result as zlib.
const uint32_t kCrcNibble[16] = {
    0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u, 0x4DB26158u, 0x5005713Cu,
    0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu, 0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu,
};

const char kHex[] = "0123456789ABCDEF";

const uint32_t kPow10U32[10] = {1000000000u, 100000000u, 10000000u, 1000000u, 100000u,
                                10000u,      1000u,      100u,      10u,      1u};

// Decimal digits of v into out (no terminator), most significant first; returns their count. By repeated
// subtraction: the AVR has no divider and a 32-bit software division per digit costs a millisecond a line.
uint8_t digits(uint32_t v, char* out) {
  uint8_t n = 0;
  for (uint8_t p = 0; p < 10; ++p) {
    char d = '0';
    while (v >= kPow10U32[p]) {
      v -= kPow10U32[p];
      ++d;
    }
    if (d != '0' || n > 0 || p == 9) out[n++] = d;
  }
  return n;
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }

int8_t hex_value(char c) {
  if (c >= '0' && c <= '9') return static_cast<int8_t>(c - '0');
  if (c >= 'A' && c <= 'F') return static_cast<int8_t>(c - 'A' + 10);
  return -1;
}

// Splits body into at most max_fields comma-separated fields; returns the count, or -1 if there are more.
int8_t split(const char* body, uint8_t length, const char** starts, uint8_t* lengths, uint8_t max_fields) {
  uint8_t n = 0;
  uint8_t start = 0;
  for (uint8_t i = 0; i <= length; ++i) {
    if (i == length || body[i] == ',') {
      if (n == max_fields) return -1;
      starts[n] = body + start;
      lengths[n] = static_cast<uint8_t>(i - start);
      ++n;
      start = static_cast<uint8_t>(i + 1);
    }
  }
  return static_cast<int8_t>(n);
}

bool text_equals(const char* text, uint8_t length, const char* word) {
  uint8_t i = 0;
  for (; i < length; ++i) {
    if (word[i] == '\0' || word[i] != text[i]) return false;
  }
  return word[i] == '\0';
}

float absf(float x) { return x < 0 ? -x : x; }

// A small bounded writer for output lines.
class Writer {
 public:
  Writer(char* buf, uint8_t cap) : buf_(buf), cap_(cap) {}
  void put(char c) {
    if (len_ < cap_) buf_[len_] = c;
    ++len_;
  }
  void str(const char* s) {
    while (*s) put(*s++);
  }
  void u32(uint32_t v) {
    char tmp[10];
    const uint8_t n = digits(v, tmp);
    for (uint8_t i = 0; i < n; ++i) put(tmp[i]);
  }
  void i32(int32_t v) {
    if (v < 0) {
      put('-');
      u32(static_cast<uint32_t>(-(v + 1)) + 1u);
    } else {
      u32(static_cast<uint32_t>(v));
    }
  }
  void fixed(float v, uint8_t decimals) {
    char tmp[24];
    const uint8_t n = format_fixed(v, decimals, tmp, sizeof tmp);
    for (uint8_t i = 0; i < n; ++i) put(tmp[i]);
  }
  void field_u32(uint32_t v) { put(','); u32(v); }
  void field_i32(int32_t v) { put(','); i32(v); }
  void field_fixed(float v, uint8_t decimals) { put(','); fixed(v, decimals); }
  // Closes the frame: "*" CRC "\n". Returns the total length, or 0 if it overflowed.
  uint8_t finish() {
    if (len_ > cap_ || len_ < 1) return 0;
    const uint32_t crc = crc32(buf_ + 1, static_cast<uint16_t>(len_ - 1));
    put('*');
    for (int8_t shift = 28; shift >= 0; shift -= 4) put(kHex[(crc >> shift) & 0xFu]);
    put('\n');
    return len_ <= cap_ ? static_cast<uint8_t>(len_) : 0;
  }
  uint16_t length() const { return len_; }
  bool overflowed() const { return len_ > cap_; }

 private:
  char* buf_;
  uint8_t cap_;
  uint16_t len_ = 0;
};

const uint8_t kTelemetryFields = 28;

}  // namespace

uint32_t crc32(const char* data, uint16_t length) {
  uint32_t crc = 0xFFFFFFFFu;
  for (uint16_t i = 0; i < length; ++i) {
    crc ^= static_cast<uint8_t>(data[i]);
    crc = (crc >> 4) ^ kCrcNibble[crc & 0xFu];
    crc = (crc >> 4) ^ kCrcNibble[crc & 0xFu];
  }
  return crc ^ 0xFFFFFFFFu;
}

LineEvent LineAssembler::feed(uint8_t byte) {
  if (byte == '\n') {
    const bool was_overflow = overflow_;
    length_ = filling_;
    if (length_ > 0 && buffer_[length_ - 1] == '\r') --length_;  // CRLF tolerated; a CR elsewhere is data
    buffer_[length_] = '\0';
    filling_ = 0;
    overflow_ = false;
    if (was_overflow || length_ > cfg::kLineMaxBytes) return LineEvent::kTooLong;
    return length_ == 0 ? LineEvent::kNone : LineEvent::kLine;
  }
  if (overflow_) return LineEvent::kNone;
  if (filling_ >= cfg::kLineMaxBytes + 1) {  // + 1: room for the CR of a CRLF
    overflow_ = true;
    return LineEvent::kNone;
  }
  buffer_[filling_++] = static_cast<char>(byte);
  return LineEvent::kNone;
}

bool parse_u32(const char* text, uint8_t length, uint32_t* out) {
  if (length == 0 || length > 10) return false;
  uint32_t v = 0;
  for (uint8_t i = 0; i < length; ++i) {
    if (!is_digit(text[i])) return false;
    const uint32_t d = static_cast<uint32_t>(text[i] - '0');
    if (v > (0xFFFFFFFFu - d) / 10u) return false;
    v = v * 10u + d;
  }
  *out = v;
  return true;
}

bool parse_decimal(const char* text, uint8_t length, float* out) {
  uint8_t i = 0;
  bool negative = false;
  if (i < length && text[i] == '-') {
    negative = true;
    ++i;
  }
  int32_t whole = 0;
  uint8_t whole_digits = 0;
  while (i < length && is_digit(text[i])) {
    if (++whole_digits > 7) return false;
    whole = whole * 10 + (text[i] - '0');
    ++i;
  }
  if (whole_digits == 0) return false;
  int32_t frac = 0;
  uint8_t frac_digits = 0;
  if (i < length && text[i] == '.') {
    ++i;
    while (i < length && is_digit(text[i])) {
      if (++frac_digits > 6) return false;
      frac = frac * 10 + (text[i] - '0');
      ++i;
    }
    if (frac_digits == 0) return false;
  }
  if (i != length) return false;
  static const float kPow10[7] = {1.0f, 10.0f, 100.0f, 1000.0f, 1e4f, 1e5f, 1e6f};
  float v = static_cast<float>(whole) + static_cast<float>(frac) / kPow10[frac_digits];
  *out = negative ? -v : v;
  return true;
}

ParseStatus parse_host_line(const char* line, uint8_t length, HostMessage* out) {
  // "$" body "*" 8 hex; body at least one character
  if (length < 11 || line[0] != '$' || line[length - 9] != '*') return ParseStatus::kMalformed;
  for (uint8_t i = 0; i < length; ++i) {
    const char c = line[i];
    if (c < 0x20 || c > 0x7E) return ParseStatus::kMalformed;
  }
  const char* body = line + 1;
  const uint8_t body_length = static_cast<uint8_t>(length - 10);
  for (uint8_t i = 0; i < body_length; ++i) {
    if (body[i] == '$' || body[i] == '*') return ParseStatus::kMalformed;
  }
  uint32_t expected = 0;
  for (uint8_t i = 0; i < 8; ++i) {
    const int8_t h = hex_value(line[length - 8 + i]);
    if (h < 0) return ParseStatus::kMalformed;
    expected = (expected << 4) | static_cast<uint32_t>(h);
  }
  if (crc32(body, body_length) != expected) return ParseStatus::kBadChecksum;

  const char* f[5];
  uint8_t n[5];
  const int8_t count = split(body, body_length, f, n, 5);
  if (count < 2 || n[0] != 1) return ParseStatus::kMalformed;
  HostMessage m{};
  if (!parse_u32(f[1], n[1], &m.seq)) return ParseStatus::kMalformed;
  switch (f[0][0]) {
    case 'V': {
      if (count != 4) return ParseStatus::kMalformed;
      if (!parse_decimal(f[2], n[2], &m.u_mps) || !parse_decimal(f[3], n[3], &m.w_radps)) {
        return ParseStatus::kMalformed;
      }
      if (absf(m.u_mps) > cfg::kMaxCommandSpeedMps || absf(m.w_radps) > cfg::kMaxCommandTurnRadps) {
        return ParseStatus::kOutOfRange;
      }
      m.type = HostType::kVelocity;
      break;
    }
    case 'S':
      if (count != 2) return ParseStatus::kMalformed;
      m.type = HostType::kStop;
      break;
    case 'P':
      if (count != 2) return ParseStatus::kMalformed;
      m.type = HostType::kPing;
      break;
    case 'C': {
      if (count != 4) return ParseStatus::kMalformed;
      if (!parse_decimal(f[3], n[3], &m.value)) return ParseStatus::kMalformed;
      float lo = 0.0f;
      float hi = 0.0f;
      if (text_equals(f[2], n[2], "kc")) {
        m.param = Param::kKc;
        lo = 0.0f;
        hi = cfg::kPidKcMax;
      } else if (text_equals(f[2], n[2], "ti")) {
        m.param = Param::kTi;
        lo = 0.0f;
        hi = cfg::kPidTiMaxS;
      } else if (text_equals(f[2], n[2], "td")) {
        m.param = Param::kTd;
        lo = 0.0f;
        hi = cfg::kPidTdMaxS;
      } else if (text_equals(f[2], n[2], "wd")) {
        m.param = Param::kWatchdog;
        lo = cfg::kWatchdogMinMs / 1000.0f;
        hi = cfg::kWatchdogMaxMs / 1000.0f;
      } else {
        return ParseStatus::kMalformed;
      }
      if (m.value < lo || m.value > hi) return ParseStatus::kOutOfRange;
      m.type = HostType::kSetParam;
      break;
    }
    default:
      return ParseStatus::kMalformed;
  }
  *out = m;
  return ParseStatus::kOk;
}

uint8_t format_fixed(float value, uint8_t decimals, char* buf, uint8_t cap) {
  static const float kScale[7] = {1.0f, 10.0f, 100.0f, 1000.0f, 1e4f, 1e5f, 1e6f};
  if (decimals > 6) decimals = 6;
  const bool negative = value < 0;
  float mag = negative ? -value : value;
  const float limit = 2.0e9f / kScale[decimals];
  if (!(mag < limit)) mag = limit;  // also catches NaN
  const uint32_t scaled = static_cast<uint32_t>(mag * kScale[decimals] + 0.5f);
  char d[10];
  const uint8_t nd = digits(scaled, d);
  // zeros in front so there is at least one digit before the point: 0.05 -> "0.050"
  const uint8_t lead_zeros = nd <= decimals ? static_cast<uint8_t>(decimals + 1 - nd) : 0;
  const uint8_t whole_digits = static_cast<uint8_t>(nd + lead_zeros - decimals);
  char tmp[24];
  uint8_t n = 0;
  if (negative && scaled != 0) tmp[n++] = '-';
  for (uint8_t i = 0; i < lead_zeros + nd; ++i) {
    if (i == whole_digits) tmp[n++] = '.';
    tmp[n++] = i < lead_zeros ? '0' : d[i - lead_zeros];
  }
  if (n > cap) return 0;
  for (uint8_t i = 0; i < n; ++i) buf[i] = tmp[i];
  return n;
}

uint8_t format_telemetry(const Telemetry& t, char* buf, uint8_t cap) {
  Writer w(buf, cap);
  w.str("$T");
  w.field_u32(t.seq);
  w.field_u32(t.time_ms);
  w.field_fixed(t.wheel_l_radps, 3);
  w.field_fixed(t.wheel_r_radps, 3);
  w.field_i32(t.enc_l);
  w.field_i32(t.enc_r);
  w.field_u32(t.enc_err_l);
  w.field_u32(t.enc_err_r);
  for (uint8_t i = 0; i < cfg::kRangeSensorCount; ++i) w.field_fixed(t.range_m[i], 3);
  w.field_fixed(t.metal_level, 3);
  w.field_u32(t.metal ? 1 : 0);
  w.field_fixed(t.battery_v, 2);
  w.field_u32(static_cast<uint8_t>(t.link));
  w.field_u32(static_cast<uint8_t>(t.watchdog));
  w.field_i32(t.pwm_l);
  w.field_i32(t.pwm_r);
  w.field_u32(t.rejected.bad_checksum);
  w.field_u32(t.rejected.malformed);
  w.field_u32(t.rejected.too_long);
  w.field_u32(t.rejected.stale_seq);
  w.field_u32(t.rejected.out_of_range);
  w.field_u32(t.loop_max_us);
  w.field_u32(t.tick_max_us);
  w.field_u32(t.flags);
  static_assert(kTelemetryFields == 28, "keep shared/robot_protocol.py in step");
  return w.finish();
}

uint8_t format_pong(uint32_t host_seq, uint32_t time_ms, char* buf, uint8_t cap) {
  Writer w(buf, cap);
  w.str("$R");
  w.field_u32(host_seq);
  w.field_u32(time_ms);
  return w.finish();
}

uint8_t format_ack(uint32_t host_seq, uint8_t code, char* buf, uint8_t cap) {
  Writer w(buf, cap);
  w.str("$A");
  w.field_u32(host_seq);
  w.field_u32(code);
  return w.finish();
}

bool parse_legacy_line(const char* line, uint8_t length, float* u_mps, float* w_radps) {
  uint8_t comma = 0xFF;
  for (uint8_t i = 0; i < length; ++i) {
    if (line[i] == ',') {
      if (comma != 0xFF) return false;
      comma = i;
    }
  }
  if (comma == 0xFF) return false;
  float u = 0;
  float w = 0;
  if (!parse_decimal(line, comma, &u)) return false;
  if (!parse_decimal(line + comma + 1, static_cast<uint8_t>(length - comma - 1), &w)) return false;
  if (absf(u) > cfg::kMaxCommandSpeedMps || absf(w) > cfg::kMaxCommandTurnRadps) return false;
  *u_mps = u;
  *w_radps = w;
  return true;
}

uint8_t format_legacy_reply(float u_mps, float w_radps, char* buf, uint8_t cap) {
  Writer w(buf, cap);
  w.fixed(u_mps, 3);
  w.str("\r\n");
  w.fixed(w_radps, 3);
  w.str("\r\n");
  if (w.overflowed()) return 0;
  return static_cast<uint8_t>(w.length());
}

bool TxQueue::push(const char* data, uint16_t length) {
  if (length > free_space()) {
    if (dropped_ != UINT16_MAX) ++dropped_;
    return false;
  }
  uint16_t tail = static_cast<uint16_t>((head_ + size_) % cfg::kTxQueueBytes);
  for (uint16_t i = 0; i < length; ++i) {
    data_[tail] = static_cast<uint8_t>(data[i]);
    tail = static_cast<uint16_t>((tail + 1) % cfg::kTxQueueBytes);
  }
  size_ = static_cast<uint16_t>(size_ + length);
  return true;
}

uint16_t TxQueue::pop(uint8_t* out, uint16_t max) {
  uint16_t n = 0;
  while (n < max && size_ > 0) {
    out[n++] = data_[head_];
    head_ = static_cast<uint16_t>((head_ + 1) % cfg::kTxQueueBytes);
    --size_;
  }
  return n;
}

}  // namespace proto
