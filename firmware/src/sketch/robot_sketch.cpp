// The thin sketch: wires the pure robot core (src/*.cpp) to the Mega's pins, timers and UARTs.
// Build flag DS_LEGACY_PROTOCOL=1 speaks the thesis protocol (SPEC 6) instead of the framed one.
#include <Arduino.h>
#include <util/atomic.h>

#include "../config.h"
#include "../quadrature.h"
#include "../ranger.h"
#include "../robot_core.h"
#include "pins.h"

#ifndef DS_LEGACY_PROTOCOL
#define DS_LEGACY_PROTOCOL 0
#endif

namespace {

core::Robot robot(DS_LEGACY_PROTOCOL ? core::Protocol::kLegacy : core::Protocol::kFramed);
quad::Decoder left_encoder;
quad::Decoder right_encoder;
rng::RoundRobin rangers;

uint32_t last_tick_us = 0;
uint32_t next_tick_ms = 0;
uint32_t loop_max_us = 0;
uint32_t tick_max_us = 0;
int16_t applied_l = 1;  // force the first write
int16_t applied_r = 1;
uint8_t echo_previous = 0;

uint8_t left_state() { return static_cast<uint8_t>((((PINE >> PE4) & 1u) << 1) | ((PINE >> PE5) & 1u)); }
uint8_t right_state() { return static_cast<uint8_t>((((PIND >> PD3) & 1u) << 1) | ((PIND >> PD2) & 1u)); }

void left_isr() { left_encoder.update(left_state()); }
void right_isr() { right_encoder.update(right_state()); }

void drive(uint8_t forward_pin, uint8_t reverse_pin, int16_t pwm) {
  if (pwm > 0) {
    analogWrite(reverse_pin, 0);
    analogWrite(forward_pin, pwm);
  } else if (pwm < 0) {
    analogWrite(forward_pin, 0);
    analogWrite(reverse_pin, -pwm);
  } else {
    analogWrite(forward_pin, 0);
    analogWrite(reverse_pin, 0);
  }
}

void apply_motors() {
  const int16_t l = robot.pwm_left();
  const int16_t r = robot.pwm_right();
  if (l != applied_l) {
    drive(pins::kLeftForward, pins::kLeftReverse, l);
    applied_l = l;
  }
  if (r != applied_r) {
    drive(pins::kRightForward, pins::kRightReverse, r);
    applied_r = r;
  }
}

void service_rangers(uint32_t now_us) {
  const int8_t fire = rangers.due(now_us);
  if (fire < 0) return;
  PCMSK0 = static_cast<uint8_t>(1u << pins::kRangeEchoPortBit[fire]);  // only the active sensor's echo
  echo_previous = PINB;
  digitalWrite(pins::kRangeTrigger[fire], HIGH);
  delayMicroseconds(cfg::kRangeTriggerUs);
  digitalWrite(pins::kRangeTrigger[fire], LOW);
}

void drain_tx() {
  uint8_t chunk[32];
  int room = Serial3.availableForWrite();
  while (room > 0 && robot.tx().size() > 0) {
    const uint16_t n = robot.tx().pop(chunk, room < static_cast<int>(sizeof chunk) ? room : sizeof chunk);
    Serial3.write(chunk, n);
    room -= n;
  }
}

void control_tick(uint32_t now_ms) {
  PORTB |= _BV(PB7);  // tick probe high
  const uint32_t t0 = micros();
  core::TickInputs in{};
  in.now_ms = now_ms;
  in.dt_us = t0 - last_tick_us;
  last_tick_us = t0;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    in.enc_raw_l = left_encoder.count();
    in.enc_raw_r = right_encoder.count();
    in.enc_err_l = left_encoder.errors();
    in.enc_err_r = right_encoder.errors();
  }
  for (uint8_t i = 0; i < cfg::kRangeSensorCount; ++i) in.range_m[i] = rangers.range_m(i);
  in.metal_adc = static_cast<uint16_t>(analogRead(pins::kMetalAnalog));
  in.battery_adc = static_cast<uint16_t>(analogRead(pins::kBatteryAnalog));
  in.loop_max_us = loop_max_us;
  in.tick_max_us = tick_max_us;
  robot.tick(in);
  apply_motors();
  const uint32_t spent = micros() - t0;
  if (spent > tick_max_us) tick_max_us = spent;
  PORTB &= static_cast<uint8_t>(~_BV(PB7));
}

}  // namespace

ISR(PCINT0_vect) {
  const uint8_t now = PINB;
  const uint8_t changed = static_cast<uint8_t>((now ^ echo_previous) & PCMSK0);
  echo_previous = now;
  if (changed) rangers.edge((now & changed) != 0, micros());
}

void setup() {
  Serial.begin(cfg::kSerialBaud);   // debug console
  Serial3.begin(cfg::kSerialBaud);  // HC-05
  pinMode(pins::kLeftForward, OUTPUT);
  pinMode(pins::kLeftReverse, OUTPUT);
  pinMode(pins::kRightForward, OUTPUT);
  pinMode(pins::kRightReverse, OUTPUT);
  pinMode(pins::kTickProbe, OUTPUT);
  apply_motors();
  pinMode(pins::kLeftEncoderA, INPUT_PULLUP);
  pinMode(pins::kLeftEncoderB, INPUT_PULLUP);
  pinMode(pins::kRightEncoderA, INPUT_PULLUP);
  pinMode(pins::kRightEncoderB, INPUT_PULLUP);
  left_encoder = quad::Decoder(left_state());
  right_encoder = quad::Decoder(right_state());
  attachInterrupt(digitalPinToInterrupt(pins::kLeftEncoderA), left_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(pins::kLeftEncoderB), left_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(pins::kRightEncoderA), right_isr, CHANGE);
  attachInterrupt(digitalPinToInterrupt(pins::kRightEncoderB), right_isr, CHANGE);
  for (uint8_t i = 0; i < cfg::kRangeSensorCount; ++i) {
    pinMode(pins::kRangeTrigger[i], OUTPUT);
    digitalWrite(pins::kRangeTrigger[i], LOW);
    pinMode(pins::kRangeEcho[i], INPUT);
  }
  PCMSK0 = 0;
  PCICR |= _BV(PCIE0);
  Serial.println(DS_LEGACY_PROTOCOL ? F("demining-swarm firmware (legacy protocol)") : F("demining-swarm firmware"));
  last_tick_us = micros();
  next_tick_ms = millis() + cfg::kControlPeriodMs;
}

void loop() {
  const uint32_t start_us = micros();
  const uint32_t now_ms = millis();
  int budget = 64;  // at most one RX buffer's worth per pass, so a flood cannot starve the control tick
  while (budget-- > 0 && Serial3.available() > 0) robot.receive(static_cast<uint8_t>(Serial3.read()), now_ms);
  robot.poll(now_ms);
  apply_motors();
  service_rangers(start_us);
  if (static_cast<int32_t>(now_ms - next_tick_ms) >= 0) {
    next_tick_ms += cfg::kControlPeriodMs;
    if (static_cast<int32_t>(now_ms - next_tick_ms) >= 0) next_tick_ms = now_ms + cfg::kControlPeriodMs;  // fell behind
    control_tick(now_ms);
  }
  drain_tx();
  const uint32_t spent = micros() - start_us;
  if (spent > loop_max_us) loop_max_us = spent;
}
