// Reads bytes on stdin and reports, for every line the robot's assembler completes, what the robot's parser
// makes of it: the firmware half of the differential test tests/hil/test_codec_differential.py.
// Output, one line per event: "OK V seq u w" | "OK S seq" | "OK P seq" | "OK C seq param value" | "REJ reason".
#include <cstdio>

#include "protocol.h"

int main() {
  proto::LineAssembler lines;
  int c;
  while ((c = getchar()) != EOF) {
    const proto::LineEvent e = lines.feed(static_cast<uint8_t>(c));
    if (e == proto::LineEvent::kTooLong) {
      puts("REJ too_long");
      continue;
    }
    if (e != proto::LineEvent::kLine) continue;
    proto::HostMessage m{};
    switch (proto::parse_host_line(lines.line(), lines.length(), &m)) {
      case proto::ParseStatus::kOk:
        break;
      case proto::ParseStatus::kMalformed:
        puts("REJ malformed");
        continue;
      case proto::ParseStatus::kBadChecksum:
        puts("REJ checksum");
        continue;
      case proto::ParseStatus::kOutOfRange:
        puts("REJ range");
        continue;
    }
    switch (m.type) {
      case proto::HostType::kVelocity:
        printf("OK V %lu %.7g %.7g\n", static_cast<unsigned long>(m.seq), m.u_mps, m.w_radps);
        break;
      case proto::HostType::kStop:
        printf("OK S %lu\n", static_cast<unsigned long>(m.seq));
        break;
      case proto::HostType::kPing:
        printf("OK P %lu\n", static_cast<unsigned long>(m.seq));
        break;
      case proto::HostType::kSetParam: {
        static const char* kNames[] = {"kc", "ti", "td", "wd"};
        printf("OK C %lu %s %.7g\n", static_cast<unsigned long>(m.seq), kNames[static_cast<int>(m.param)], m.value);
        break;
      }
    }
  }
  return 0;
}
