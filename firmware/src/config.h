// Robot settings: every number of the firmware, named, with its unit (defaults of SPEC sections 1 and 2).
// Pure header: no Arduino include, so the host tests compile the very same values.
#pragma once
#include <stdint.h>

namespace cfg {

// --- timing
constexpr uint32_t kControlPeriodMs = 100;             // ts of every loop (SPEC 1)
constexpr float kControlPeriodS = kControlPeriodMs / 1000.0f;

// --- geometry and drive (SPEC 1)
constexpr float kWheelRadiusM = 0.016f;
constexpr float kWheelSeparationM = 0.084f;
constexpr float kMaxWheelSpeedRadps = 43.0f;            // 100 % speed
constexpr int16_t kPwmMax = 255;                        // 100 % PWM
// L298N + gearmotor dead zone: |PWM| up to this does not turn the wheel; above it the speed grows from 0
// (static friction). The controller's output is mapped onto (kPwmDeadZone, kPwmMax] to linearize it.
constexpr int16_t kPwmDeadZone = 20;
constexpr float kPwmMinOutputPct = 0.1f;                // PID outputs below this are 0 PWM
constexpr int32_t kEncoderCountsPerRev = 1206;          // x4 decoding
// Raw quadrature counts are counter-clockwise positive (SPEC 2); the wheels are mirrored on the axle, so
// forward motion is clockwise on the left wheel. Multiply raw counts by these to get wheel-forward counts.
constexpr int8_t kEncoderSignLeft = -1;
constexpr int8_t kEncoderSignRight = 1;

// --- wheel PID, standard form, normalized units: % of kMaxWheelSpeedRadps in, % of kPwmMax out (SPEC 2)
constexpr float kPidKc = 0.31f;
constexpr float kPidTiS = 0.09f;
constexpr float kPidTdS = 0.02f;
constexpr float kPidOutputLimitPct = 100.0f;            // +-255 PWM
constexpr float kPercent = 100.0f;

// --- safety
constexpr uint32_t kWatchdogDefaultMs = 300;            // no valid velocity command for this long stops the motors
constexpr uint32_t kWatchdogMinMs = 50;
constexpr uint32_t kWatchdogMaxMs = 10000;
constexpr uint32_t kLinkLostMs = 1000;                  // no valid line at all for this long: link lost
constexpr float kMaxCommandSpeedMps = 2.0f;             // a command beyond these is refused, not clamped
constexpr float kMaxCommandTurnRadps = 60.0f;
// Stall: |PWM| at least this share of full scale while the wheel turns slower than kStallSpeedPct.
constexpr float kStallPwmPct = 40.0f;
constexpr float kStallSpeedPct = 2.0f;
constexpr uint8_t kStallTicks = 3;

// --- parameter limits (host "C" lines)
constexpr float kPidKcMax = 100.0f;
constexpr float kPidTiMaxS = 1000.0f;                   // ti = 0 disables the integral
constexpr float kPidTdMaxS = 100.0f;

// --- serial line protocol
constexpr uint32_t kSerialBaud = 115200;                // HC-05 on Serial3 (SPEC 1)
constexpr uint8_t kLineMaxBytes = 96;                   // longer host lines are rejected whole
constexpr uint16_t kTxQueueBytes = 512;                 // robot -> host queue, drained without blocking
constexpr uint8_t kTxLineMaxBytes = 200;

// --- HC-SR04 ultrasonic rangers, fired one at a time, round robin (SPEC 1)
constexpr uint8_t kRangeSensorCount = 4;
constexpr uint32_t kRangeSlotUs = 25000;                // one sensor per slot: each sensor every 100 ms
constexpr float kRangeMinM = 0.02f;
constexpr float kRangeMaxM = 4.0f;
constexpr float kSoundSpeedMps = 343.0f;
constexpr uint32_t kRangeTriggerUs = 10;                // trigger pulse width

// --- metal detector (analog level) and battery monitor
constexpr float kAdcRefV = 5.0f;
constexpr uint16_t kAdcFullScale = 1023;
constexpr float kMetalThreshold = 0.5f;                 // level (0..1) at or above which metal is reported
constexpr float kBatteryDividerRatio = 3.0f;            // battery volts per volt at the pin

}  // namespace cfg
