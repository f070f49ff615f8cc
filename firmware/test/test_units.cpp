// Host tests of the pure firmware units: quadrature, kinematics, PID, watchdog, link, rangers.
#include <gtest/gtest.h>

#include <cmath>

#include "config.h"
#include "kinematics.h"
#include "pid.h"
#include "quadrature.h"
#include "ranger.h"
#include "watchdog.h"

namespace {

// Independent oracle: position of a state on the x4 cycle 00 -> 01 -> 11 -> 10.
int cycle_position(uint8_t s) {
  const int pos[4] = {0, 1, 3, 2};
  return pos[s];
}

TEST(Quadrature, EveryTransitionMatchesTheCycleOracle) {
  for (uint8_t a = 0; a < 4; ++a) {
    for (uint8_t b = 0; b < 4; ++b) {
      const int diff = ((cycle_position(b) - cycle_position(a)) % 4 + 4) % 4;
      const int expected = diff == 0 ? 0 : diff == 1 ? 1 : diff == 3 ? -1 : quad::kError;
      EXPECT_EQ(quad::step(a, b), expected) << int(a) << "->" << int(b);
    }
  }
}

TEST(Quadrature, SpecTableCounterClockwiseIsPositive) {
  EXPECT_EQ(quad::step(0b00, 0b01), 1);
  EXPECT_EQ(quad::step(0b01, 0b11), 1);
  EXPECT_EQ(quad::step(0b11, 0b10), 1);
  EXPECT_EQ(quad::step(0b10, 0b00), 1);
  EXPECT_EQ(quad::step(0b00, 0b10), -1);
  EXPECT_EQ(quad::step(0b00, 0b11), quad::kError);
  EXPECT_EQ(quad::step(0b01, 0b10), quad::kError);
}

TEST(Quadrature, DecoderCountsRevolutionsAndErrors) {
  quad::Decoder d(0);
  const uint8_t fwd[4] = {0b01, 0b11, 0b10, 0b00};
  for (int i = 0; i < cfg::kEncoderCountsPerRev; ++i) d.update(fwd[i % 4]);
  EXPECT_EQ(d.count(), cfg::kEncoderCountsPerRev);
  EXPECT_EQ(d.errors(), 0);
  // backwards half a revolution
  const uint8_t at_position[4] = {0b00, 0b01, 0b11, 0b10};
  for (int i = 0; i < cfg::kEncoderCountsPerRev / 2; ++i) {
    d.update(at_position[(cycle_position(d.state()) + 3) % 4]);
  }
  EXPECT_EQ(d.count(), cfg::kEncoderCountsPerRev / 2);
  // a missed edge: counted as an error, the count does not move
  const int32_t before = d.count();
  const uint8_t s = d.state();
  d.update(static_cast<uint8_t>(s ^ 0b11));
  EXPECT_EQ(d.errors(), 1);
  EXPECT_EQ(d.count(), before);
  d.update(d.state());  // unchanged state: nothing
  EXPECT_EQ(d.count(), before);
}

TEST(Kinematics, RoundTripAndSpecFormulas) {
  const kin::Geometry g{cfg::kWheelRadiusM, cfg::kWheelSeparationM};
  const kin::Wheels w = kin::wheels_from_body({0.2f, 1.0f}, g);
  EXPECT_NEAR(w.right_radps, (0.2 + 0.084 * 1.0 / 2) / 0.016, 1e-4);
  EXPECT_NEAR(w.left_radps, (0.2 - 0.084 * 1.0 / 2) / 0.016, 1e-4);
  const kin::Body b = kin::body_from_wheels(w, g);
  EXPECT_NEAR(b.u_mps, 0.2, 1e-6);
  EXPECT_NEAR(b.w_radps, 1.0, 1e-5);
}

TEST(Kinematics, LimitKeepsTheRatio) {
  const kin::Wheels w = kin::limit_wheels({-20.0f, 86.0f}, 43.0f);
  EXPECT_NEAR(w.right_radps, 43.0, 1e-4);
  EXPECT_NEAR(w.left_radps, -10.0, 1e-4);
  const kin::Wheels same = kin::limit_wheels({10.0f, -43.0f}, 43.0f);
  EXPECT_EQ(same.left_radps, 10.0f);
}

TEST(Kinematics, WheelSpeedFromCountsMatchesTheThesisConstant) {
  // the thesis firmware: n * 5.21 / dt_ms
  const float w = kin::wheel_speed_radps(100, 100000, cfg::kEncoderCountsPerRev);
  EXPECT_NEAR(w, 100 * 5.21 / 100.0, 0.01);
  EXPECT_NEAR(w, 2 * M_PI * 100 / (1206 * 0.1), 1e-3);
  EXPECT_EQ(kin::wheel_speed_radps(5, 0, 1206), 0.0f);
}

TEST(Pid, DiscreteFormOfTheSpec) {
  ctl::Pid pid({0.31f, 0.09f, 0.02f}, 0.1f, 100.0f);
  // first sample: I = 0.1 * 10, D = 0 (no previous error)
  EXPECT_NEAR(pid.step(10.0f, 0.0f), 0.31 * (10 + 1.0 / 0.09), 1e-4);
  // second: e = 5, I = 1.5, D = (5 - 10) / 0.1
  EXPECT_NEAR(pid.step(10.0f, 5.0f), 0.31 * (5 + 1.5 / 0.09 + 0.02 * -50), 1e-4);
}

TEST(Pid, ClampAndAntiWindup) {
  ctl::Pid pid({0.31f, 0.09f, 0.0f}, 0.1f, 100.0f);
  for (int i = 0; i < 200; ++i) {
    const float out = pid.step(100.0f, 0.0f);  // unreachable: saturated all along
    ASSERT_LE(out, 100.0f);
    ASSERT_GE(out, -100.0f);
  }
  EXPECT_TRUE(pid.saturated());
  // the integral's share never exceeds the limit
  EXPECT_LE(0.31f * pid.integral() / 0.09f, 100.0f + 1e-3f);
  // after the error flips sign, the output leaves saturation within a few samples (a windup of 200
  // samples would hold it at +100 for ~200 more)
  int samples = 0;
  while (pid.step(0.0f, 10.0f) >= 100.0f && samples < 200) ++samples;
  EXPECT_LT(samples, 5);
}

TEST(Pid, NoIntegralWhenTiIsZero) {
  ctl::Pid pid({1.0f, 0.0f, 0.0f}, 0.1f, 100.0f);
  EXPECT_FLOAT_EQ(pid.step(10.0f, 0.0f), 10.0f);
  EXPECT_FLOAT_EQ(pid.step(10.0f, 0.0f), 10.0f);
}

TEST(Watchdog, TripsAtTheTimeoutNotBefore) {
  safety::CommandWatchdog wd(300);
  EXPECT_FALSE(wd.motors_enabled());
  wd.command(1000);
  EXPECT_TRUE(wd.motors_enabled());
  EXPECT_FALSE(wd.poll(1299));
  EXPECT_TRUE(wd.poll(1300));
  EXPECT_EQ(wd.state(), proto::WatchdogState::kTripped);
  EXPECT_FALSE(wd.poll(1400));  // trips once
  wd.command(1500);
  EXPECT_TRUE(wd.motors_enabled());
  wd.stop();
  EXPECT_EQ(wd.state(), proto::WatchdogState::kIdle);
  // millis() wrap-around
  wd.command(0xFFFFFF00u);
  EXPECT_FALSE(wd.poll(0x00000010u));
  EXPECT_TRUE(wd.poll(0x00000100u));
}

TEST(Link, SequenceNumbersAndStates) {
  safety::Link link(1000);
  EXPECT_EQ(link.state(), proto::LinkState::kIdle);
  EXPECT_TRUE(link.accept(500, 0));  // any first seq
  EXPECT_FALSE(link.accept(500, 10));  // repeated
  EXPECT_FALSE(link.accept(499, 10));  // stale
  EXPECT_TRUE(link.accept(501, 10));
  EXPECT_TRUE(link.accept(0xFFFFFFFFu, 20) == false);  // "behind" by wrap arithmetic
  link.poll(1009);
  EXPECT_EQ(link.state(), proto::LinkState::kConnected);
  link.poll(1010);
  EXPECT_EQ(link.state(), proto::LinkState::kLost);
  EXPECT_TRUE(link.accept(3, 1100));  // a restarted host resynchronizes after a loss
  EXPECT_EQ(link.state(), proto::LinkState::kConnected);
}

TEST(Ranger, EchoWidthRoundTripAndLimits) {
  for (float r : {0.05f, 0.5f, 1.0f, 3.9f}) {
    EXPECT_NEAR(rng::echo_to_range_m(rng::range_to_echo_us(r)), r, 0.001);
  }
  EXPECT_EQ(rng::echo_to_range_m(rng::range_to_echo_us(0.01f)), 0.0f);
  EXPECT_EQ(rng::echo_to_range_m(rng::range_to_echo_us(5.0f)), 0.0f);
}

TEST(Ranger, RoundRobinFiresEachSensorPerPeriodAndTimesOut) {
  rng::RoundRobin rr;
  uint32_t t = 1000;
  int fired[4] = {};
  for (int slot = 0; slot < 8; ++slot) {
    const int8_t s = rr.due(t);
    ASSERT_GE(s, 0);
    fired[s]++;
    EXPECT_EQ(rr.due(t + 100), -1);  // not again within the slot
    if (s == 1) {  // sensor 1 sees 1 m; the others no echo
      rr.edge(true, t + 300);
      rr.edge(false, t + 300 + rng::range_to_echo_us(1.0f));
    }
    t += cfg::kRangeSlotUs;
  }
  rr.due(t);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(fired[i], 2);
  EXPECT_NEAR(rr.range_m(1), 1.0, 0.002);
  EXPECT_EQ(rr.range_m(0), 0.0f);
  EXPECT_EQ(rr.range_m(2), 0.0f);
}

}  // namespace
