/* Hardware-in-the-loop harness: runs the robot's real ELF in simavr (ATmega2560, 16 MHz) with simulated
 * motors, encoders, ultrasonic rangers, metal detector and battery, and bridges Serial3 (the HC-05 link) and
 * Serial0 (the debug console) to pseudo-terminals.
 *
 * stdout: one JSON object per line (ready, state, ack, error, crashed, bye); stdin: one JSON command per line.
 * The protocol is documented in firmware/hil/README.md.
 *
 * Motors: simavr does not model phase-correct PWM waveforms, so the duty of each L298N input is read from the
 * timer registers (the COM bits say whether the pin is driven by its compare unit, OCRn gives the duty) or,
 * when the compare unit is off, from the PORT bit. Each wheel runs the normalized FOPDT of SPEC section 2 on a
 * fine step and produces x4 quadrature edges on the encoder pins.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "sim_time.h"

#include "mini_json.h"

/* the UART's input FIFO accessors (simavr declares the type in avr_uart.h, defines them in its .c) */
DEFINE_FIFO(uint16_t, uart_fifo);

#define F_CPU_HZ 16000000.0
#define N_RANGERS 4
#define OUT_CAP 65536
#define IN_CAP 4096
#define STDIN_CAP 4096

/* ------------------------------------------------------------------------------------------------------ */
/* parameters (defaults: SPEC sections 1 and 2; the thesis-robot profile) */

typedef struct {
  double motor_gain;          /* K of the normalized FOPDT */
  double motor_dead_time_s;   /* L */
  double motor_time_constant_s; /* T */
  double max_wheel_speed_radps; /* 100 % speed */
  int pwm_dead_zone;          /* |PWM| below this does not turn the motor */
  int counts_per_rev;         /* x4 counts per wheel revolution */
  int sign_left, sign_right;  /* raw (counter-clockwise positive) counts per wheel-forward count */
  double model_step_s;        /* motor model and encoder step */
  double sound_speed_mps;
  double range_min_m, range_max_m;
  double echo_delay_s;        /* trigger falling edge to echo rising edge */
  double battery_divider;     /* battery volts per volt at the pin */
  double adc_ref_v;
  double state_period_s;      /* periodic state lines, sim time; 0 = only on request */
} params_t;

static params_t P = {
    .motor_gain = 1.6116,
    .motor_dead_time_s = 0.0837,
    .motor_time_constant_s = 0.0453,
    .max_wheel_speed_radps = 43.0,
    .pwm_dead_zone = 20,
    .counts_per_rev = 1206,
    .sign_left = -1,
    .sign_right = 1,
    .model_step_s = 50e-6,
    .sound_speed_mps = 343.0,
    .range_min_m = 0.02,
    .range_max_m = 4.0,
    .echo_delay_s = 200e-6,
    .battery_divider = 3.0,
    .adc_ref_v = 5.0,
    .state_period_s = 0.1,
};

typedef enum { MODE_REALTIME, MODE_FREE, MODE_STEP } run_mode_t;
static const char *mode_name(run_mode_t m) {
  return m == MODE_REALTIME ? "realtime" : m == MODE_FREE ? "free" : "step";
}

/* ------------------------------------------------------------------------------------------------------ */
/* state */

static avr_t *avr;
static FILE *out; /* the JSON channel: the original stdout; fd 1 itself is pointed at stderr */
static run_mode_t mode = MODE_REALTIME;
static bool quit_requested;

/* a PWM-capable pin: compare-unit bits in a TCCRnA register, OCRn (8 or 16 bit), and its PORT bit */
typedef struct {
  uint16_t tccr_a;
  uint8_t com_shift;
  uint16_t ocr_low, ocr_high; /* ocr_high 0 for 8-bit timers */
  uint16_t port;
  uint8_t bit;
} pwm_pin_t;

typedef struct {
  const char *name;
  pwm_pin_t forward, reverse;
  char enc_port_a, enc_port_b;
  int enc_bit_a, enc_bit_b;
  avr_irq_t *irq_a, *irq_b;
  int sign;
  bool stalled;
  double *delay; /* dead-time line of the normalized input, % */
  int delay_len, delay_pos;
  double y_pct;        /* FOPDT output, % of max speed */
  double speed_radps;  /* wheel speed after the stall */
  double position;     /* wheel-forward counts, continuous */
  long emitted;        /* wheel-forward counts emitted as edges */
  int pwm;             /* signed PWM equivalent, -255..255 */
} wheel_t;

static wheel_t wheels[2] = {
    {.name = "left",
     .forward = {0xA0, 2, 0xAC, 0xAD, 0x102, 5}, /* pin 8: OC4C, PH5 */
     .reverse = {0xB0, 4, 0xB4, 0, 0x102, 6},    /* pin 9: OC2B, PH6 */
     .enc_port_a = 'E', .enc_bit_a = 4, .enc_port_b = 'E', .enc_bit_b = 5},
    {.name = "right",
     .forward = {0xB0, 6, 0xB3, 0, 0x25, 4},     /* pin 10: OC2A, PB4 */
     .reverse = {0x80, 6, 0x88, 0x89, 0x25, 5},  /* pin 11: OC1A, PB5 */
     .enc_port_a = 'D', .enc_bit_a = 3, .enc_port_b = 'D', .enc_bit_b = 2},
};

typedef struct {
  int index;
  int trigger_bit; /* PA0, PA2, PA4, PA6 */
  int echo_bit;    /* PB0..PB3 */
  avr_irq_t *echo_irq;
  double range_m;  /* 0 = nothing in range: no echo */
  uint32_t last_trigger;
  bool busy;
  unsigned long pulses;
} ranger_t;

static ranger_t rangers[N_RANGERS];
static double metal_level = 0.0;
static double battery_v = 12.0;

typedef struct {
  char name;
  int master;
  int slave;
  char path[128];
  bool xoff;
  uint8_t in[IN_CAP];
  int in_len, in_pos;
  uint8_t out[OUT_CAP];
  int out_len;
  unsigned long long rx_bytes, tx_bytes, dropped;
  double last_rx_s;
  avr_irq_t *irq_input;
  avr_uart_t *uart;
} bridge_t;

static bridge_t bridges[2] = {{.name = '3'}, {.name = '0'}};

/* counters since the last "mark" */
static double motion_s;        /* time with any PWM != 0 */
static double last_motion_s = -1;
static int max_abs_pwm;
static long enc_at_mark[2];
/* since start */
static unsigned long unexpected_resets, commanded_resets;
static bool crashed;

/* tick probe (PB7 high during a control tick) */
static avr_cycle_count_t tick_rise, tick_prev_rise;
static unsigned long tick_count;
static avr_cycle_count_t tick_work_max, tick_period_min = (avr_cycle_count_t)-1, tick_period_max;

static double sim_s(void) { return (double)avr->cycle / F_CPU_HZ; }

static double wall_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void logger(avr_t *a, const int level, const char *format, va_list ap) {
  (void)a;
  if (level > LOG_ERROR) return; /* simavr warns on every write to a timer mode it does not model */
  vfprintf(stderr, format, ap);  /* never stdout: that is the JSON channel */
}

/* ------------------------------------------------------------------------------------------------------ */
/* motors and encoders */

static double pin_duty(const pwm_pin_t *p) {
  const uint8_t com = (avr->data[p->tccr_a] >> p->com_shift) & 3u;
  if (com == 2 || com == 3) {
    unsigned ocr = avr->data[p->ocr_low];
    if (p->ocr_high) ocr |= (unsigned)avr->data[p->ocr_high] << 8;
    if (ocr > 255) ocr = 255; /* Arduino's 8-bit PWM on every timer */
    const double d = ocr / 255.0;
    return com == 2 ? d : 1.0 - d;
  }
  return (avr->data[p->port] >> p->bit) & 1u ? 1.0 : 0.0;
}

static void set_encoder_pins(wheel_t *w) {
  static const uint8_t gray[4] = {0, 1, 3, 2}; /* count mod 4 -> state 2A+B (SPEC 2) */
  const long raw = w->sign * w->emitted;
  const uint8_t s = gray[((raw % 4) + 4) % 4];
  avr_raise_irq(w->irq_a, (s >> 1) & 1u);
  avr_raise_irq(w->irq_b, s & 1u);
}

static avr_cycle_count_t model_step(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)param;
  const double dt = P.model_step_s;
  const double alpha = 1.0 - exp(-dt / P.motor_time_constant_s);
  bool moving = false;
  for (int i = 0; i < 2; i++) {
    wheel_t *w = &wheels[i];
    const double duty = pin_duty(&w->forward) - pin_duty(&w->reverse);
    w->pwm = (int)lround(duty * 255.0);
    if (w->pwm != 0) moving = true;
    if (abs(w->pwm) > max_abs_pwm) max_abs_pwm = abs(w->pwm);
    /* dead zone with static friction: no torque up to the dead zone, then linear up to full speed */
    const int beyond = abs(w->pwm) - P.pwm_dead_zone;
    const double input_pct = beyond <= 0 ? 0.0 : (w->pwm > 0 ? 1 : -1) * beyond * 100.0 / (255 - P.pwm_dead_zone);
    const double delayed = w->delay[w->delay_pos];
    w->delay[w->delay_pos] = input_pct;
    w->delay_pos = (w->delay_pos + 1) % w->delay_len;
    w->y_pct += alpha * (P.motor_gain * delayed - w->y_pct);
    if (w->stalled) w->y_pct = 0.0;
    w->speed_radps = w->y_pct / 100.0 * P.max_wheel_speed_radps;
    w->position += w->speed_radps * dt * P.counts_per_rev / (2.0 * M_PI);
    const long target = (long)floor(w->position);
    if (target != w->emitted) { /* one edge per step: never a jump of two states */
      w->emitted += target > w->emitted ? 1 : -1;
      set_encoder_pins(w);
    }
  }
  if (moving) {
    motion_s += dt;
    last_motion_s = (double)when / F_CPU_HZ;
  }
  return when + avr_usec_to_cycles(a, (uint32_t)(P.model_step_s * 1e6));
}

/* ------------------------------------------------------------------------------------------------------ */
/* HC-SR04 */

static avr_cycle_count_t echo_fall(avr_t *a, avr_cycle_count_t when, void *param) {
  (void)a;
  (void)when;
  ranger_t *r = param;
  avr_raise_irq(r->echo_irq, 0);
  r->busy = false;
  return 0;
}

static avr_cycle_count_t echo_rise(avr_t *a, avr_cycle_count_t when, void *param) {
  ranger_t *r = param;
  avr_raise_irq(r->echo_irq, 1);
  const double width_s = 2.0 * r->range_m / P.sound_speed_mps;
  avr_cycle_timer_register(a, (avr_cycle_count_t)llround(width_s * F_CPU_HZ), echo_fall, r);
  r->pulses++;
  (void)when;
  return 0;
}

static void trigger_changed(avr_irq_t *irq, uint32_t value, void *param) {
  ranger_t *r = param;
  const uint32_t previous = r->last_trigger;
  r->last_trigger = value;
  (void)irq;
  if (!(previous && !value)) return; /* act on the trigger's falling edge */
  if (r->busy || r->range_m < P.range_min_m || r->range_m > P.range_max_m) return; /* nothing: no echo */
  r->busy = true;
  avr_cycle_timer_register(avr, (avr_cycle_count_t)llround(P.echo_delay_s * F_CPU_HZ), echo_rise, r);
}

/* ------------------------------------------------------------------------------------------------------ */
/* analog inputs */

static void set_analog(void) {
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0),
                (uint32_t)lround(battery_v / P.battery_divider * 1000.0));
  avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC1),
                (uint32_t)lround(metal_level * P.adc_ref_v * 1000.0));
}

/* ------------------------------------------------------------------------------------------------------ */
/* tick probe */

static void probe_changed(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)param;
  if (value) {
    if (tick_prev_rise) {
      const avr_cycle_count_t period = avr->cycle - tick_prev_rise;
      if (period < tick_period_min) tick_period_min = period;
      if (period > tick_period_max) tick_period_max = period;
    }
    tick_prev_rise = tick_rise = avr->cycle;
  } else if (tick_rise) {
    const avr_cycle_count_t work = avr->cycle - tick_rise;
    if (work > tick_work_max) tick_work_max = work;
    tick_count++;
  }
}

/* ------------------------------------------------------------------------------------------------------ */
/* UART <-> pty */

static void uart_out(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  bridge_t *b = param;
  b->tx_bytes++;
  if (b->out_len < OUT_CAP) b->out[b->out_len++] = (uint8_t)value;
  else b->dropped++;
}

static void uart_xon(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  ((bridge_t *)param)->xoff = false;
}

static void uart_xoff(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  (void)value;
  ((bridge_t *)param)->xoff = true;
}

static int bridge_open(bridge_t *b) {
  if (openpty(&b->master, &b->slave, NULL, NULL, NULL) != 0) return -1;
  struct termios t;
  tcgetattr(b->slave, &t);
  cfmakeraw(&t); /* no echo, no line discipline: bytes pass untouched */
  tcsetattr(b->slave, TCSANOW, &t);
  fcntl(b->master, F_SETFL, fcntl(b->master, F_GETFL) | O_NONBLOCK);
  snprintf(b->path, sizeof b->path, "%s", ttyname(b->slave));
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(b->name), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP); /* no console echo, no usleep per poll */
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(b->name), &flags);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(b->name), UART_IRQ_OUTPUT), uart_out, b);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(b->name), UART_IRQ_OUT_XON), uart_xon, b);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(b->name), UART_IRQ_OUT_XOFF), uart_xoff, b);
  b->irq_input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ(b->name), UART_IRQ_INPUT);
  for (avr_io_t *io = avr->io_port; io; io = io->next) {
    if (io->kind && strcmp(io->kind, "uart") == 0 && ((avr_uart_t *)io)->name == b->name) b->uart = (avr_uart_t *)io;
  }
  return b->uart ? 0 : -1;
}

static void bridge_service(bridge_t *b) {
  if (b->out_len > 0) {
    const ssize_t n = write(b->master, b->out, (size_t)b->out_len);
    if (n > 0) {
      memmove(b->out, b->out + n, (size_t)(b->out_len - n));
      b->out_len -= (int)n;
    }
  }
  if (b->in_pos == b->in_len) {
    b->in_pos = b->in_len = 0;
    const ssize_t n = read(b->master, b->in, IN_CAP);
    if (n > 0) b->in_len = (int)n;
  }
  /* Feed the UART only while it has room: XOFF says its 64-byte input FIFO is full, and bytes raised then
   * are lost. simavr raises XON again only when the firmware polls UCSRnA with the FIFO empty, which the
   * Arduino core may not do for a whole tick, so the FIFO's own state decides when to resume. */
  while (b->in_pos < b->in_len && !uart_fifo_isfull(&b->uart->input)) {
    avr_raise_irq(b->irq_input, b->in[b->in_pos++]);
    b->rx_bytes++;
    b->last_rx_s = sim_s();
  }
}

/* ------------------------------------------------------------------------------------------------------ */
/* JSON out */

static void print_state(const char *event) {
  fprintf(out, "{\"event\":\"%s\",\"t_s\":%.6f,\"cycle\":%llu,\"mode\":\"%s\",", event, sim_s(),
         (unsigned long long)avr->cycle, mode_name(mode));
  fprintf(out, "\"pwm\":[%d,%d],\"wheel_radps\":[%.4f,%.4f],\"enc\":[%ld,%ld],\"stalled\":[%s,%s],", wheels[0].pwm,
         wheels[1].pwm, wheels[0].speed_radps, wheels[1].speed_radps, wheels[0].emitted, wheels[1].emitted,
         wheels[0].stalled ? "true" : "false", wheels[1].stalled ? "true" : "false");
  fprintf(out, "\"ranges_m\":[%.4f,%.4f,%.4f,%.4f],\"echo_pulses\":[%lu,%lu,%lu,%lu],\"metal_level\":%.4f,\"battery_v\":%.3f,",
         rangers[0].range_m, rangers[1].range_m, rangers[2].range_m, rangers[3].range_m, rangers[0].pulses,
         rangers[1].pulses, rangers[2].pulses, rangers[3].pulses, metal_level, battery_v);
  fprintf(out, "\"serial3\":{\"rx\":%llu,\"tx\":%llu,\"dropped\":%llu,\"last_rx_s\":%.6f},", bridges[0].rx_bytes,
         bridges[0].tx_bytes, bridges[0].dropped, bridges[0].last_rx_s);
  fprintf(out, "\"serial0\":{\"rx\":%llu,\"tx\":%llu,\"dropped\":%llu},", bridges[1].rx_bytes, bridges[1].tx_bytes,
         bridges[1].dropped);
  fprintf(out, "\"motion_s\":%.6f,\"last_motion_s\":%.6f,\"max_abs_pwm\":%d,\"enc_moved\":[%ld,%ld],", motion_s,
         last_motion_s, max_abs_pwm, wheels[0].emitted - enc_at_mark[0], wheels[1].emitted - enc_at_mark[1]);
  fprintf(out, "\"tick\":{\"count\":%lu,\"work_max_cycles\":%llu,\"period_min_cycles\":%llu,\"period_max_cycles\":%llu},",
         tick_count, (unsigned long long)tick_work_max,
         (unsigned long long)(tick_period_min == (avr_cycle_count_t)-1 ? 0 : tick_period_min),
         (unsigned long long)tick_period_max);
  fprintf(out, "\"unexpected_resets\":%lu,\"resets\":%lu,\"crashed\":%s,\"pc\":%u}\n", unexpected_resets,
         commanded_resets, crashed ? "true" : "false", (unsigned)avr->pc);
  fflush(out);
}

static void reply_error(const char *message) {
  fprintf(out, "{\"event\":\"error\",\"message\":\"%s\"}\n", message);
  fflush(out);
}

static void reply_ack(const char *cmd) {
  fprintf(out, "{\"event\":\"ack\",\"cmd\":\"%s\",\"t_s\":%.6f}\n", cmd, sim_s());
  fflush(out);
}

/* ------------------------------------------------------------------------------------------------------ */
/* control commands */

static double step_until_s = -1.0;

static void mark(void) {
  motion_s = 0;
  last_motion_s = -1;
  max_abs_pwm = 0;
  for (int i = 0; i < 2; i++) enc_at_mark[i] = wheels[i].emitted;
}

static void handle_command(const char *line) {
  mj_object o;
  char err[128];
  if (mj_parse(line, &o, err, sizeof err) != 0) {
    reply_error(err);
    return;
  }
  const mj_value *cmd = mj_get(&o, "cmd");
  if (!cmd || cmd->type != MJ_STRING) {
    reply_error("missing \\\"cmd\\\"");
    return;
  }
  const char *c = cmd->text;
  if (strcmp(c, "quit") == 0) {
    quit_requested = true;
  } else if (strcmp(c, "state") == 0) {
    print_state("state");
    return;
  } else if (strcmp(c, "stall") == 0) {
    const mj_value *wheel = mj_get(&o, "wheel");
    const mj_value *on = mj_get(&o, "on");
    const bool value = on ? (on->type == MJ_BOOL ? on->boolean : on->number != 0) : true;
    const char *which = wheel && wheel->type == MJ_STRING ? wheel->text : "";
    if (strcmp(which, "left") && strcmp(which, "right") && strcmp(which, "both")) {
      reply_error("stall: \\\"wheel\\\" must be left, right or both");
      return;
    }
    if (!strcmp(which, "left") || !strcmp(which, "both")) wheels[0].stalled = value;
    if (!strcmp(which, "right") || !strcmp(which, "both")) wheels[1].stalled = value;
  } else if (strcmp(c, "reset") == 0) {
    commanded_resets++;
    avr_reset(avr);
    for (int i = 0; i < 2; i++) set_encoder_pins(&wheels[i]);
    set_analog();
  } else if (strcmp(c, "set_ranges") == 0) {
    const mj_value *r = mj_get(&o, "ranges_m");
    if (!r || r->type != MJ_ARRAY || r->array_len != N_RANGERS) {
      reply_error("set_ranges: \\\"ranges_m\\\" must be an array of 4 numbers (metres, 0 = no echo)");
      return;
    }
    for (int i = 0; i < N_RANGERS; i++) rangers[i].range_m = r->array[i] > 0 ? r->array[i] : 0.0;
  } else if (strcmp(c, "set_metal") == 0) {
    const mj_value *level = mj_get(&o, "level");
    const mj_value *on = mj_get(&o, "on");
    if (level && level->type == MJ_NUMBER && level->number >= 0 && level->number <= 1) {
      metal_level = level->number;
    } else if (on && on->type == MJ_BOOL) {
      metal_level = on->boolean ? 0.9 : 0.05;
    } else {
      reply_error("set_metal: give \\\"on\\\" (bool) or \\\"level\\\" (0..1)");
      return;
    }
    set_analog();
  } else if (strcmp(c, "set_battery") == 0) {
    const mj_value *v = mj_get(&o, "volts");
    if (!v || v->type != MJ_NUMBER || v->number < 0 || v->number > 15.0) {
      reply_error("set_battery: \\\"volts\\\" must be a number in 0..15");
      return;
    }
    battery_v = v->number;
    set_analog();
  } else if (strcmp(c, "mark") == 0) {
    mark();
  } else if (strcmp(c, "mode") == 0) {
    const mj_value *m = mj_get(&o, "mode");
    if (m && m->type == MJ_STRING && !strcmp(m->text, "realtime")) mode = MODE_REALTIME;
    else if (m && m->type == MJ_STRING && !strcmp(m->text, "free")) mode = MODE_FREE;
    else if (m && m->type == MJ_STRING && !strcmp(m->text, "step")) mode = MODE_STEP;
    else {
      reply_error("mode: \\\"mode\\\" must be realtime, free or step");
      return;
    }
  } else if (strcmp(c, "step") == 0) {
    const mj_value *dt = mj_get(&o, "dt_s");
    if (mode != MODE_STEP || !dt || dt->type != MJ_NUMBER || dt->number <= 0 || dt->number > 60) {
      reply_error("step: needs mode step and \\\"dt_s\\\" in (0, 60]");
      return;
    }
    step_until_s = sim_s() + dt->number;
    return; /* answered by a "stepped" state line when done */
  } else {
    reply_error("unknown cmd (known: quit, state, stall, reset, set_ranges, set_metal, set_battery, mark, mode, step)");
    return;
  }
  reply_ack(c);
}

static char stdin_buf[STDIN_CAP];
static int stdin_len;
static bool stdin_eof;

static void service_stdin(int timeout_ms) {
  if (stdin_eof) return;
  struct pollfd pfd = {.fd = STDIN_FILENO, .events = POLLIN};
  if (poll(&pfd, 1, timeout_ms) <= 0) return;
  const ssize_t n = read(STDIN_FILENO, stdin_buf + stdin_len, (size_t)(STDIN_CAP - 1 - stdin_len));
  if (n <= 0) {
    stdin_eof = true; /* the controller is gone: stop */
    quit_requested = true;
    return;
  }
  stdin_len += (int)n;
  for (;;) {
    char *nl = memchr(stdin_buf, '\n', (size_t)stdin_len);
    if (!nl) break;
    *nl = '\0';
    if (nl != stdin_buf) handle_command(stdin_buf);
    const int used = (int)(nl - stdin_buf) + 1;
    memmove(stdin_buf, nl + 1, (size_t)(stdin_len - used));
    stdin_len -= used;
  }
  if (stdin_len == STDIN_CAP - 1) stdin_len = 0; /* an over-long line: dropped */
}

/* ------------------------------------------------------------------------------------------------------ */

static void usage(void) {
  fprintf(stderr,
          "usage: hil_harness --elf FILE [--mode realtime|free|step] [--state-period-s S] [--battery-v V]\n"
          "                   [--max-sim-s S] [--dead-zone PWM] [--motor-gain K] [--dead-time-s L]\n"
          "                   [--time-constant-s T] [--max-wheel-speed-radps W] [--counts-per-rev N]\n");
}

int main(int argc, char **argv) {
  const char *elf_path = NULL;
  double max_sim_s = 0;
  static struct option opts[] = {
      {"elf", required_argument, 0, 'e'},           {"mode", required_argument, 0, 'm'},
      {"state-period-s", required_argument, 0, 's'}, {"battery-v", required_argument, 0, 'b'},
      {"max-sim-s", required_argument, 0, 'x'},     {"dead-zone", required_argument, 0, 'z'},
      {"motor-gain", required_argument, 0, 'k'},    {"dead-time-s", required_argument, 0, 'l'},
      {"time-constant-s", required_argument, 0, 't'}, {"max-wheel-speed-radps", required_argument, 0, 'w'},
      {"counts-per-rev", required_argument, 0, 'c'}, {"help", no_argument, 0, 'h'},
      {0, 0, 0, 0}};
  int opt;
  while ((opt = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    switch (opt) {
      case 'e': elf_path = optarg; break;
      case 'm':
        if (!strcmp(optarg, "realtime")) mode = MODE_REALTIME;
        else if (!strcmp(optarg, "free")) mode = MODE_FREE;
        else if (!strcmp(optarg, "step")) mode = MODE_STEP;
        else { usage(); return 2; }
        break;
      case 's': P.state_period_s = atof(optarg); break;
      case 'b': battery_v = atof(optarg); break;
      case 'x': max_sim_s = atof(optarg); break;
      case 'z': P.pwm_dead_zone = atoi(optarg); break;
      case 'k': P.motor_gain = atof(optarg); break;
      case 'l': P.motor_dead_time_s = atof(optarg); break;
      case 't': P.motor_time_constant_s = atof(optarg); break;
      case 'w': P.max_wheel_speed_radps = atof(optarg); break;
      case 'c': P.counts_per_rev = atoi(optarg); break;
      default: usage(); return 2;
    }
  }
  if (!elf_path) {
    usage();
    return 2;
  }
  signal(SIGPIPE, SIG_IGN);
  out = fdopen(dup(STDOUT_FILENO), "w");
  dup2(STDERR_FILENO, STDOUT_FILENO); /* simavr prints its UART setup with printf */
  avr_global_logger_set(logger);

  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(elf_path, &fw) != 0) {
    fprintf(out, "{\"event\":\"error\",\"message\":\"cannot read ELF %s\"}\n", elf_path);
    return 1;
  }
  avr = avr_make_mcu_by_name("atmega2560");
  if (!avr) {
    fprintf(out, "{\"event\":\"error\",\"message\":\"simavr has no atmega2560 core\"}\n");
    return 1;
  }
  avr_init(avr);
  avr->log = LOG_WARNING;
  avr->frequency = (uint32_t)F_CPU_HZ;
  avr->vcc = avr->avcc = avr->aref = (uint32_t)(P.adc_ref_v * 1000);
  avr_load_firmware(avr, &fw);
  avr->frequency = (uint32_t)F_CPU_HZ;

  for (int i = 0; i < 2; i++) {
    if (bridge_open(&bridges[i]) != 0) {
      fprintf(out, "{\"event\":\"error\",\"message\":\"openpty failed: %s\"}\n", strerror(errno));
      return 1;
    }
  }
  const int delay_len = (int)lround(P.motor_dead_time_s / P.model_step_s);
  for (int i = 0; i < 2; i++) {
    wheel_t *w = &wheels[i];
    w->sign = i == 0 ? P.sign_left : P.sign_right;
    w->delay_len = delay_len > 0 ? delay_len : 1;
    w->delay = calloc((size_t)w->delay_len, sizeof(double));
    w->irq_a = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(w->enc_port_a), w->enc_bit_a);
    w->irq_b = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(w->enc_port_b), w->enc_bit_b);
    set_encoder_pins(w);
  }
  for (int i = 0; i < N_RANGERS; i++) {
    ranger_t *r = &rangers[i];
    r->index = i;
    r->trigger_bit = 2 * i;
    r->echo_bit = i;
    r->echo_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), r->echo_bit);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), r->trigger_bit), trigger_changed, r);
  }
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 7), probe_changed, NULL);
  set_analog();
  avr_cycle_timer_register(avr, avr_usec_to_cycles(avr, (uint32_t)(P.model_step_s * 1e6)), model_step, NULL);

  fprintf(out, "{\"event\":\"ready\",\"serial3\":\"%s\",\"serial0\":\"%s\",\"mode\":\"%s\",\"elf\":\"%s\",\"f_cpu\":%.0f,"
         "\"mcu\":\"atmega2560\"}\n",
         bridges[0].path, bridges[1].path, mode_name(mode), elf_path, F_CPU_HZ);
  fflush(out);

  const avr_cycle_count_t slice = (avr_cycle_count_t)(F_CPU_HZ / 2000.0); /* 0.5 ms of AVR time */
  double next_state_s = P.state_period_s;
  const double wall_start = wall_s();
  double sim_at_pace = 0.0, wall_at_pace = wall_start;
  run_mode_t paced_mode = mode;
  uint32_t last_pc = avr->pc;

  while (!quit_requested) {
    const bool running = mode != MODE_STEP || step_until_s >= 0;
    if (running && !crashed) {
      const avr_cycle_count_t end = avr->cycle + slice;
      while (avr->cycle < end) {
        const int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
          crashed = true;
          print_state("crashed");
          break;
        }
        if (avr->pc == 0 && last_pc != 0) unexpected_resets++; /* a jump to the reset vector */
        last_pc = avr->pc;
      }
      for (int i = 0; i < 2; i++) bridge_service(&bridges[i]);
      service_stdin(0);
      if (P.state_period_s > 0 && sim_s() >= next_state_s) {
        print_state("state");
        next_state_s += P.state_period_s;
      }
      if (mode == MODE_STEP && sim_s() >= step_until_s) {
        step_until_s = -1.0;
        print_state("stepped");
      }
      if (max_sim_s > 0 && sim_s() >= max_sim_s) break;
      if (mode != paced_mode) {
        paced_mode = mode;
        sim_at_pace = sim_s();
        wall_at_pace = wall_s();
      }
      if (mode == MODE_REALTIME) {
        const double ahead = (sim_s() - sim_at_pace) - (wall_s() - wall_at_pace);
        if (ahead > 0.002) {
          struct timespec ts = {0, (long)(ahead * 1e9)};
          nanosleep(&ts, NULL);
        }
      }
    } else {
      for (int i = 0; i < 2; i++) bridge_service(&bridges[i]);
      service_stdin(5);
    }
  }
  for (int i = 0; i < 2; i++) bridge_service(&bridges[i]);
  fprintf(out, "{\"event\":\"bye\",\"t_s\":%.6f,\"wall_s\":%.3f}\n", sim_s(), wall_s() - wall_start);
  fflush(out);
  return 0;
}
