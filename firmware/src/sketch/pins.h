// Arduino Mega 2560 pin map of the robot (SPEC section 1). Arduino pin numbers; no Arduino header.
#pragma once
#include <stdint.h>

namespace pins {

// L298N inputs: IN1/IN2 drive the left motor, IN3/IN4 the right one (PWM on the forward or reverse input).
constexpr uint8_t kLeftForward = 8;    // PH5, OC4C
constexpr uint8_t kLeftReverse = 9;    // PH6, OC2B
constexpr uint8_t kRightForward = 10;  // PB4, OC2A
constexpr uint8_t kRightReverse = 11;  // PB5, OC1A

// Quadrature encoders on external interrupts (A, B per wheel).
constexpr uint8_t kLeftEncoderA = 2;    // PE4, INT4
constexpr uint8_t kLeftEncoderB = 3;    // PE5, INT5
constexpr uint8_t kRightEncoderA = 18;  // PD3, INT3
constexpr uint8_t kRightEncoderB = 19;  // PD2, INT2

// HC-SR04: triggers on port A, echoes on PB0..PB3 (pin-change interrupts PCINT0..3).
constexpr uint8_t kRangeTrigger[4] = {22, 24, 26, 28};  // PA0, PA2, PA4, PA6
constexpr uint8_t kRangeEcho[4] = {53, 52, 51, 50};     // PB0, PB1, PB2, PB3
constexpr uint8_t kRangeEchoPortBit[4] = {0, 1, 2, 3};

// Analog inputs: battery through a divider, metal detector level.
constexpr uint8_t kBatteryAnalog = 0;  // A0
constexpr uint8_t kMetalAnalog = 1;    // A1

// High while a control tick runs: lets the harness time the loop in cycles.
constexpr uint8_t kTickProbe = 13;  // PB7

}  // namespace pins
