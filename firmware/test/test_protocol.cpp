// Host tests of the line protocol: framing, numbers, golden lines shared with the Python codec, garbage.
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "protocol.h"

namespace {

std::string frame(const std::string& body) {
  char hex[9];
  snprintf(hex, sizeof hex, "%08X", proto::crc32(body.data(), static_cast<uint16_t>(body.size())));
  return "$" + body + "*" + hex;
}

proto::ParseStatus parse(const std::string& line, proto::HostMessage* m) {
  return proto::parse_host_line(line.data(), static_cast<uint8_t>(line.size()), m);
}

TEST(Crc32, StandardCheckValue) {
  EXPECT_EQ(proto::crc32("123456789", 9), 0xCBF43926u);
  EXPECT_EQ(proto::crc32("", 0), 0u);
}

TEST(Numbers, DecimalGrammar) {
  float v = 0;
  const char* good[] = {"0", "-1", "12.5", "-0.000001", "9999999.999999"};
  const float val[] = {0.0f, -1.0f, 12.5f, -0.000001f, 9999999.999999f};
  for (int i = 0; i < 5; ++i) {
    ASSERT_TRUE(proto::parse_decimal(good[i], static_cast<uint8_t>(strlen(good[i])), &v)) << good[i];
    EXPECT_FLOAT_EQ(v, val[i]);
  }
  for (const char* bad : {"", "-", ".5", "1.", "1e3", "+1", "1.2.3", "12345678", "0.1234567", " 1", "1,2", "nan"}) {
    EXPECT_FALSE(proto::parse_decimal(bad, static_cast<uint8_t>(strlen(bad)), &v)) << bad;
  }
  uint32_t u = 0;
  EXPECT_TRUE(proto::parse_u32("4294967295", 10, &u));
  EXPECT_EQ(u, 4294967295u);
  EXPECT_FALSE(proto::parse_u32("4294967296", 10, &u));
  EXPECT_FALSE(proto::parse_u32("-1", 2, &u));
}

TEST(Numbers, FixedFormatting) {
  char buf[24];
  auto fmt = [&](float x, uint8_t d) { return std::string(buf, proto::format_fixed(x, d, buf, sizeof buf)); };
  EXPECT_EQ(fmt(12.515f, 3), "12.515");
  EXPECT_EQ(fmt(-0.05f, 3), "-0.050");
  EXPECT_EQ(fmt(-0.0001f, 3), "0.000");
  EXPECT_EQ(fmt(0.0f, 2), "0.00");
  EXPECT_EQ(fmt(7.0f, 0), "7");
  EXPECT_EQ(fmt(1e12f, 3), "2000000.000");  // saturates instead of overflowing
}

TEST(Frames, ParsesEachHostMessage) {
  proto::HostMessage m{};
  ASSERT_EQ(parse(frame("V,7,0.2000,-0.5000"), &m), proto::ParseStatus::kOk);
  EXPECT_EQ(m.type, proto::HostType::kVelocity);
  EXPECT_EQ(m.seq, 7u);
  EXPECT_FLOAT_EQ(m.u_mps, 0.2f);
  EXPECT_FLOAT_EQ(m.w_radps, -0.5f);
  ASSERT_EQ(parse(frame("S,8"), &m), proto::ParseStatus::kOk);
  EXPECT_EQ(m.type, proto::HostType::kStop);
  ASSERT_EQ(parse(frame("P,9"), &m), proto::ParseStatus::kOk);
  EXPECT_EQ(m.type, proto::HostType::kPing);
  ASSERT_EQ(parse(frame("C,10,wd,0.5"), &m), proto::ParseStatus::kOk);
  EXPECT_EQ(m.param, proto::Param::kWatchdog);
  EXPECT_FLOAT_EQ(m.value, 0.5f);
}

TEST(Frames, RejectsByReason) {
  proto::HostMessage m{};
  EXPECT_EQ(parse("V,7,0.2,0.5", &m), proto::ParseStatus::kMalformed);
  std::string good = frame("V,7,0.2000,0.5000");
  std::string bad = good;
  bad[5] = '3';
  EXPECT_EQ(parse(bad, &m), proto::ParseStatus::kBadChecksum);
  std::string lower = good;
  for (auto& c : lower) c = static_cast<char>(tolower(c));
  EXPECT_NE(parse(lower, &m), proto::ParseStatus::kOk);
  EXPECT_EQ(parse(frame("V,7,2.5,0"), &m), proto::ParseStatus::kOutOfRange);
  EXPECT_EQ(parse(frame("V,7,0,61"), &m), proto::ParseStatus::kOutOfRange);
  EXPECT_EQ(parse(frame("C,7,wd,0.01"), &m), proto::ParseStatus::kOutOfRange);
  EXPECT_EQ(parse(frame("C,7,xx,1"), &m), proto::ParseStatus::kMalformed);
  EXPECT_EQ(parse(frame("V,7,0.2"), &m), proto::ParseStatus::kMalformed);
  EXPECT_EQ(parse(frame("V,7,0.2,0.1,9"), &m), proto::ParseStatus::kMalformed);
  EXPECT_EQ(parse(frame("Q,7"), &m), proto::ParseStatus::kMalformed);
  EXPECT_EQ(parse(frame("VV,7"), &m), proto::ParseStatus::kMalformed);
  EXPECT_EQ(parse(frame("S,-1"), &m), proto::ParseStatus::kMalformed);
  std::string ctl = frame("S,1");
  ctl[2] = '\x01';
  EXPECT_EQ(parse(ctl, &m), proto::ParseStatus::kMalformed);
}

TEST(Lines, AssemblerBoundsAndCrlf) {
  proto::LineAssembler a;
  std::string ok = "abc\r\n";
  proto::LineEvent e = proto::LineEvent::kNone;
  for (char c : ok) e = a.feed(static_cast<uint8_t>(c));
  EXPECT_EQ(e, proto::LineEvent::kLine);
  EXPECT_EQ(std::string(a.line(), a.length()), "abc");
  EXPECT_EQ(a.feed('\n'), proto::LineEvent::kNone);  // empty line
  for (int i = 0; i < cfg::kLineMaxBytes; ++i) a.feed('x');
  EXPECT_EQ(a.feed('\n'), proto::LineEvent::kLine);  // exactly the maximum fits
  for (int i = 0; i <= cfg::kLineMaxBytes; ++i) a.feed('x');
  EXPECT_EQ(a.feed('\n'), proto::LineEvent::kTooLong);  // one more does not
  for (int i = 0; i < 1000; ++i) a.feed('x');
  EXPECT_EQ(a.feed('\n'), proto::LineEvent::kTooLong);
  for (char c : ok) e = a.feed(static_cast<uint8_t>(c));
  EXPECT_EQ(e, proto::LineEvent::kLine);  // recovers on the next line
  // a CR inside a line is data (a mutation), not a line ending: the frame it sits in must not parse
  const std::string good = frame("V,1,0.2000,0.0000");
  std::string with_cr = good;
  with_cr.insert(5, "\r");
  for (char c : with_cr + "\n") e = a.feed(static_cast<uint8_t>(c));
  ASSERT_EQ(e, proto::LineEvent::kLine);
  proto::HostMessage m{};
  EXPECT_NE(proto::parse_host_line(a.line(), a.length(), &m), proto::ParseStatus::kOk);
  for (char c : good + "\r\n") e = a.feed(static_cast<uint8_t>(c));
  EXPECT_EQ(proto::parse_host_line(a.line(), a.length(), &m), proto::ParseStatus::kOk);
}

TEST(TxQueue, WholeLinesOrNothing) {
  proto::TxQueue q;
  std::string line(300, 'a');
  EXPECT_TRUE(q.push(line.data(), 300));
  EXPECT_FALSE(q.push(line.data(), 300));
  EXPECT_EQ(q.size(), 300);
  EXPECT_EQ(q.dropped_lines(), 1);
  uint8_t out[512];
  EXPECT_EQ(q.pop(out, 100), 100);
  EXPECT_TRUE(q.push(line.data(), 300));  // wraps around the ring
  EXPECT_EQ(q.pop(out, 512), 500);
  EXPECT_EQ(q.size(), 0);
}

std::vector<std::string> split_ws(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> out;
  std::string w;
  while (in >> w) out.push_back(w);
  return out;
}

std::vector<std::string> split_commas(const std::string& s) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == ',') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  out.push_back(cur);
  return out;
}

TEST(Golden, SameLinesAsThePythonCodec) {
  std::ifstream in(FIRMWARE_TEST_DIR "/golden_lines.txt");
  ASSERT_TRUE(in.good()) << "missing " FIRMWARE_TEST_DIR "/golden_lines.txt";
  std::string row;
  int checked = 0;
  while (std::getline(in, row)) {
    if (row.empty() || row[0] == '#') continue;
    const auto w = split_ws(row);
    const std::string& line = w[1];
    if (w[0] == "H") {
      proto::HostMessage m{};
      ASSERT_EQ(parse(line, &m), proto::ParseStatus::kOk) << line;
      EXPECT_EQ(m.seq, std::stoul(w[3])) << line;
      if (w[2] == "V") {
        EXPECT_FLOAT_EQ(m.u_mps, std::stof(w[4]));
        EXPECT_FLOAT_EQ(m.w_radps, std::stof(w[5]));
      } else if (w[2] == "C") {
        EXPECT_FLOAT_EQ(m.value, std::stof(w[5]));
      }
    } else {
      // rebuild the message from the line's own fields, format it, compare byte for byte
      const std::string body = line.substr(1, line.size() - 10);
      const auto f = split_commas(body);
      char buf[cfg::kTxLineMaxBytes];
      uint8_t n = 0;
      if (w[0] == "T") {
        ASSERT_EQ(f.size(), 28u);
        proto::Telemetry t{};
        t.seq = static_cast<uint32_t>(std::stoul(f[1]));
        t.time_ms = static_cast<uint32_t>(std::stoul(f[2]));
        t.wheel_l_radps = std::stof(f[3]);
        t.wheel_r_radps = std::stof(f[4]);
        t.enc_l = static_cast<int32_t>(std::stol(f[5]));
        t.enc_r = static_cast<int32_t>(std::stol(f[6]));
        t.enc_err_l = static_cast<uint16_t>(std::stoul(f[7]));
        t.enc_err_r = static_cast<uint16_t>(std::stoul(f[8]));
        for (int i = 0; i < 4; ++i) t.range_m[i] = std::stof(f[9 + i]);
        t.metal_level = std::stof(f[13]);
        t.metal = f[14] == "1";
        t.battery_v = std::stof(f[15]);
        t.link = static_cast<proto::LinkState>(std::stoi(f[16]));
        t.watchdog = static_cast<proto::WatchdogState>(std::stoi(f[17]));
        t.pwm_l = static_cast<int16_t>(std::stoi(f[18]));
        t.pwm_r = static_cast<int16_t>(std::stoi(f[19]));
        t.rejected.bad_checksum = static_cast<uint16_t>(std::stoul(f[20]));
        t.rejected.malformed = static_cast<uint16_t>(std::stoul(f[21]));
        t.rejected.too_long = static_cast<uint16_t>(std::stoul(f[22]));
        t.rejected.stale_seq = static_cast<uint16_t>(std::stoul(f[23]));
        t.rejected.out_of_range = static_cast<uint16_t>(std::stoul(f[24]));
        t.loop_max_us = static_cast<uint32_t>(std::stoul(f[25]));
        t.tick_max_us = static_cast<uint32_t>(std::stoul(f[26]));
        t.flags = static_cast<uint8_t>(std::stoul(f[27]));
        n = proto::format_telemetry(t, buf, sizeof buf);
      } else if (w[0] == "R") {
        n = proto::format_pong(static_cast<uint32_t>(std::stoul(f[1])), static_cast<uint32_t>(std::stoul(f[2])), buf,
                               sizeof buf);
      } else if (w[0] == "A") {
        n = proto::format_ack(static_cast<uint32_t>(std::stoul(f[1])), static_cast<uint8_t>(std::stoul(f[2])), buf,
                              sizeof buf);
      }
      ASSERT_GT(n, 0);
      EXPECT_EQ(std::string(buf, n), line + "\n");
    }
    ++checked;
  }
  EXPECT_GE(checked, 10);
}

TEST(Garbage, RandomBytesNeverParse) {
  std::mt19937 rng(1234);
  proto::LineAssembler a;
  int lines = 0;
  for (int i = 0; i < 200000; ++i) {
    const uint8_t b = static_cast<uint8_t>(rng());
    if (a.feed(b) == proto::LineEvent::kLine) {
      proto::HostMessage m{};
      ASSERT_NE(proto::parse_host_line(a.line(), a.length(), &m), proto::ParseStatus::kOk);
      ++lines;
    }
  }
  EXPECT_GT(lines, 10);
}

TEST(Garbage, MutatedValidLinesNeverParse) {
  std::mt19937 rng(99);
  const std::string good = frame("V,123,0.3000,-1.2000");
  int rejected = 0;
  for (int i = 0; i < 20000; ++i) {
    std::string s = good;
    const int kind = static_cast<int>(rng() % 4);
    const size_t pos = rng() % s.size();
    if (kind == 0) {  // flip one bit
      s[pos] = static_cast<char>(s[pos] ^ (1 << (rng() % 8)));
    } else if (kind == 1) {  // delete
      s.erase(pos, 1 + rng() % 3);
    } else if (kind == 2) {  // insert
      s.insert(pos, 1, static_cast<char>(rng() % 256));
    } else {  // swap two neighbours that differ
      size_t q = pos + 1 < s.size() ? pos + 1 : pos - 1;
      if (s[pos] == s[q]) s[pos] = static_cast<char>(s[pos] ^ 1);
      std::swap(s[pos], s[q]);
    }
    if (s == good) continue;
    // through the assembler, byte by byte, as the robot receives it
    proto::LineAssembler a;
    for (char c : s + "\n") {
      if (a.feed(static_cast<uint8_t>(c)) == proto::LineEvent::kLine) {
        proto::HostMessage m{};
        ASSERT_NE(proto::parse_host_line(a.line(), a.length(), &m), proto::ParseStatus::kOk) << s;
      }
    }
    ++rejected;
  }
  EXPECT_GT(rejected, 19000);
}

TEST(Legacy, ParseAndFormat) {
  float u = 0;
  float w = 0;
  ASSERT_TRUE(proto::parse_legacy_line("0.2,-0.5", 8, &u, &w));
  EXPECT_FLOAT_EQ(u, 0.2f);
  EXPECT_FLOAT_EQ(w, -0.5f);
  EXPECT_FALSE(proto::parse_legacy_line("0.2", 3, &u, &w));
  EXPECT_FALSE(proto::parse_legacy_line("0.2,0.5,1", 9, &u, &w));
  EXPECT_FALSE(proto::parse_legacy_line("a,b", 3, &u, &w));
  EXPECT_FALSE(proto::parse_legacy_line("9,0", 3, &u, &w));  // beyond the speed limit
  char buf[64];
  const uint8_t n = proto::format_legacy_reply(0.1999f, -0.5f, buf, sizeof buf);
  EXPECT_EQ(std::string(buf, n), "0.200\r\n-0.500\r\n");
}

}  // namespace
