// The robot core in a simulated closed loop: FOPDT motors (SPEC 2) on a 50 us step, quadrature edges into
// the decoders, control ticks every 100 ms, commands as framed lines. Limits are checked at every tick.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <algorithm>
#include <cstring>
#include <deque>
#include <random>
#include <string>

#include "config.h"
#include "kinematics.h"
#include "protocol.h"
#include "quadrature.h"
#include "robot_core.h"

namespace {

constexpr double kGain = 1.6116;
constexpr double kDeadTimeS = 0.0837;
constexpr double kTimeConstantS = 0.0453;
constexpr int kDeadZonePwm = 20;
constexpr double kStepS = 50e-6;

struct Motor {
  std::deque<double> delay = std::deque<double>(static_cast<size_t>(kDeadTimeS / kStepS + 0.5), 0.0);
  double y_pct = 0;
  double position = 0;  // wheel-forward counts
  long emitted = 0;
  bool stalled = false;
  int sign = 1;
  quad::Decoder decoder{0};

  double speed_radps() const { return y_pct / 100.0 * cfg::kMaxWheelSpeedRadps; }
  void step(int pwm) {
    // dead zone with static friction: no torque up to kDeadZonePwm, then linear up to full speed
    const int mag = std::abs(pwm) - kDeadZonePwm;
    const double in = mag <= 0 ? 0.0 : (pwm > 0 ? 1 : -1) * mag * 100.0 / (cfg::kPwmMax - kDeadZonePwm);
    delay.push_back(in);
    const double u = delay.front();
    delay.pop_front();
    y_pct += (1.0 - std::exp(-kStepS / kTimeConstantS)) * (kGain * u - y_pct);
    if (stalled) y_pct = 0;
    position += speed_radps() * kStepS * cfg::kEncoderCountsPerRev / (2 * M_PI);
    const long target = static_cast<long>(std::floor(position));
    if (target != emitted) {
      emitted += target > emitted ? 1 : -1;
      static const uint8_t gray[4] = {0, 1, 3, 2};
      const long raw = sign * emitted;
      decoder.update(gray[((raw % 4) + 4) % 4]);
    }
  }
};

class ClosedLoop : public ::testing::Test {
 protected:
  explicit ClosedLoop(core::Protocol p = core::Protocol::kFramed) : robot(p) {
    left.sign = cfg::kEncoderSignLeft;
    right.sign = cfg::kEncoderSignRight;
  }

  void send(const std::string& line) {
    for (char c : line) robot.receive(static_cast<uint8_t>(c), now_ms());
  }
  void velocity(float u, float w) {
    char body[64];
    char a[16], b[16];
    a[proto::format_fixed(u, 4, a, sizeof a)] = '\0';
    b[proto::format_fixed(w, 4, b, sizeof b)] = '\0';
    snprintf(body, sizeof body, "V,%u,%s,%s", ++seq, a, b);
    char hex[9];
    snprintf(hex, sizeof hex, "%08X", proto::crc32(body, static_cast<uint16_t>(strlen(body))));
    send(std::string("$") + body + "*" + hex + "\n");
  }
  uint32_t now_ms() const { return static_cast<uint32_t>(t_us / 1000); }

  // Runs for duration_s; calls on_tick after each control tick. Commands are resent every period_s if > 0.
  template <typename F>
  void run(double duration_s, F on_tick, float u = 0, float w = 0, double resend_s = 0) {
    const uint64_t end = t_us + static_cast<uint64_t>(duration_s * 1e6);
    uint64_t next_resend = t_us;
    while (t_us < end) {
      if (resend_s > 0 && t_us >= next_resend) {
        velocity(u, w);
        next_resend += static_cast<uint64_t>(resend_s * 1e6);
      }
      left.step(robot.pwm_left());
      right.step(robot.pwm_right());
      t_us += static_cast<uint64_t>(kStepS * 1e6);
      robot.poll(now_ms());
      if (t_us >= next_tick_us) {
        core::TickInputs in{};
        in.now_ms = now_ms();
        in.dt_us = static_cast<uint32_t>(t_us - last_tick_us);
        last_tick_us = t_us;
        next_tick_us += cfg::kControlPeriodMs * 1000;
        in.enc_raw_l = left.decoder.count();
        in.enc_raw_r = right.decoder.count();
        in.enc_err_l = left.decoder.errors();
        in.enc_err_r = right.decoder.errors();
        in.metal_adc = 0;
        in.battery_adc = 818;
        robot.tick(in);
        uint8_t sink[512];
        last_tx = std::string(reinterpret_cast<char*>(sink), robot.tx().pop(sink, sizeof sink));
        // limits at every tick
        ASSERT_LE(std::abs(robot.pwm_left()), cfg::kPwmMax);
        ASSERT_LE(std::abs(robot.pwm_right()), cfg::kPwmMax);
        ASSERT_LE(std::fabs(robot.target().left_radps), cfg::kMaxWheelSpeedRadps + 1e-3);
        ASSERT_LE(std::fabs(robot.target().right_radps), cfg::kMaxWheelSpeedRadps + 1e-3);
        ASSERT_EQ(left.decoder.errors(), 0);
        on_tick();
      }
    }
  }

  core::Robot robot;
  Motor left, right;
  uint64_t t_us = 0;
  uint64_t next_tick_us = cfg::kControlPeriodMs * 1000;
  uint64_t last_tick_us = 0;
  uint32_t seq = 0;
  std::string last_tx;
};

TEST_F(ClosedLoop, ReachesWheelSpeedsWithin5PercentAndMatchesUW) {
  const float u = 0.15f, w = 1.0f;
  const kin::Wheels want = kin::wheels_from_body({u, w}, {cfg::kWheelRadiusM, cfg::kWheelSeparationM});
  int steady = 0;
  double sum_u = 0, sum_w = 0;
  run(
      4.0,
      [&] {
        if (t_us > 2000000) {
          EXPECT_NEAR(robot.measured().left_radps, want.left_radps, 0.05 * std::fabs(want.left_radps));
          EXPECT_NEAR(robot.measured().right_radps, want.right_radps, 0.05 * std::fabs(want.right_radps));
          const kin::Body b = kin::body_from_wheels(robot.measured(), {cfg::kWheelRadiusM, cfg::kWheelSeparationM});
          EXPECT_NEAR(b.u_mps, u, 0.05 * u);
          EXPECT_NEAR(b.w_radps, w, 0.10 * w);  // a difference of wheel speeds: one tick's ripple counts double
          sum_u += b.u_mps;
          sum_w += b.w_radps;
          ++steady;
        }
      },
      u, w, 0.1);
  EXPECT_GE(steady, 19);
  EXPECT_NEAR(sum_u / steady, u, 0.05 * u);
  EXPECT_NEAR(sum_w / steady, w, 0.05 * w);
  EXPECT_EQ(last_tx.substr(0, 3), "$T,");
}

TEST_F(ClosedLoop, SaturatingCommandIsScaledAndPwmClamped) {
  int saturated = 0;
  run(
      3.0,
      [&] {
        if (std::abs(robot.pwm_right()) == cfg::kPwmMax) ++saturated;
        // the thesis PID overshoots a full-scale step (dead time > half a sample); judge the steady state
        if (t_us > 2000000) {
          EXPECT_NEAR(robot.measured().right_radps, cfg::kMaxWheelSpeedRadps, 0.05 * cfg::kMaxWheelSpeedRadps);
        }
      },
      1.0f, 20.0f, 0.1);  // both wheels far beyond 43 rad/s: scaled together
  const kin::Wheels t = robot.target();
  EXPECT_NEAR(std::max(std::fabs(t.left_radps), std::fabs(t.right_radps)), cfg::kMaxWheelSpeedRadps, 1e-3);
}

TEST_F(ClosedLoop, SilenceStopsTheMotorsAfterTheWatchdogTime) {
  run(1.0, [] {}, 0.2f, 0.0f, 0.05);
  ASSERT_NE(robot.pwm_left(), 0);
  const uint64_t last_command_us = t_us - static_cast<uint64_t>(std::fmod(t_us / 1e6, 0.05) * 1e6);
  uint64_t stopped_us = 0;
  const uint64_t start = t_us;
  while (t_us < start + 1000000 && stopped_us == 0) {
    run(kStepS, [] {});
    if (robot.pwm_left() == 0 && robot.pwm_right() == 0) stopped_us = t_us;
  }
  ASSERT_NE(stopped_us, 0u);
  const double latency_ms = (stopped_us - last_command_us) / 1000.0;
  EXPECT_GE(latency_ms, cfg::kWatchdogDefaultMs - 1);
  EXPECT_LE(latency_ms, cfg::kWatchdogDefaultMs + 1.5);  // checked on every loop pass, not only per tick
  EXPECT_EQ(robot.watchdog_state(), proto::WatchdogState::kTripped);
}

TEST_F(ClosedLoop, StalledWheelIsFlagged) {
  right.stalled = true;
  run(2.0, [] {}, 0.2f, 0.0f, 0.1);
  EXPECT_EQ(robot.flags() & proto::kFlagStallRight, proto::kFlagStallRight);
  EXPECT_EQ(robot.flags() & proto::kFlagStallLeft, 0);
  EXPECT_NEAR(robot.measured().right_radps, 0.0, 1e-6);
}

TEST_F(ClosedLoop, GarbageAndStaleLinesNeverMoveAMotor) {
  std::mt19937 rng(5);
  run(0.3, [&] {
    for (int i = 0; i < 300; ++i) robot.receive(static_cast<uint8_t>(rng()), now_ms());
    EXPECT_EQ(robot.pwm_left(), 0);
    EXPECT_EQ(robot.pwm_right(), 0);
  });
  send("\n");             // ends the garbage's unfinished line
  velocity(0.2f, 0.0f);  // seq 1
  const uint32_t good_seq = seq;
  run(0.5, [] {});
  // replaying an older sequence number is refused
  seq = good_seq - 1;
  const uint16_t stale_before = robot.rejected().stale_seq;
  velocity(0.2f, 0.0f);
  EXPECT_EQ(robot.rejected().stale_seq, stale_before + 1);
  EXPECT_GT(robot.rejected().total(), 0u);
}

TEST_F(ClosedLoop, ParameterSetChangesTheWatchdog) {
  char body[] = "C,1,wd,1.0";
  char hex[9];
  snprintf(hex, sizeof hex, "%08X", proto::crc32(body, static_cast<uint16_t>(strlen(body))));
  send(std::string("$") + body + "*" + hex + "\n");
  seq = 1;
  EXPECT_EQ(robot.watchdog_ms(), 1000u);
  uint8_t sink[64];
  const std::string ack(reinterpret_cast<char*>(sink), robot.tx().pop(sink, sizeof sink));
  EXPECT_EQ(ack.substr(0, 7), "$A,1,0*");
  velocity(0.2f, 0.0f);
  run(0.8, [] {});
  EXPECT_NE(robot.pwm_left(), 0);  // still running at 800 ms with a 1 s watchdog
}

class LegacyLoop : public ClosedLoop {
 protected:
  LegacyLoop() : ClosedLoop(core::Protocol::kLegacy) {}
};

TEST_F(LegacyLoop, AnswersTwoLinesWithMeasuredUAndW) {
  float u = 0.1f, w = 0.5f;
  for (int i = 0; i < 30; ++i) {
    send("0.1,0.5\n");
    run(0.1, [] {});
  }
  ASSERT_EQ(std::count(last_tx.begin(), last_tx.end(), '\n'), 2) << last_tx;
  const float mu = std::stof(last_tx.substr(0, last_tx.find('\r')));
  const float mw = std::stof(last_tx.substr(last_tx.find('\n') + 1));
  EXPECT_NEAR(mu, u, 0.05 * u);
  EXPECT_NEAR(mw, w, 0.05 * w);
}

}  // namespace
