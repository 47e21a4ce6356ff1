// SR-ARM serial bridge firmware: the microcontroller owns the 1 kHz clock.
//
// Board: Teensy 4.0 / 4.1 (600 MHz Cortex-M7, native USB serial; the baud rate is ignored).
// Build: Arduino IDE + Teensyduino, or `arduino-cli compile --fqbn teensy:avr:teensy40`.
// The protocol (COBS + CRC-16/CCITT-FALSE frames, version 1) is protocol.h/.cpp, tested on the
// host against ../protocol_vectors.txt; the host side is hardware/serial_daq.py, and
// hardware/device.py is this same state machine in Python (the emulator runs it).
//
// Analog front end (see ../README.md for the schematic notes):
//   sensor  ±10 V (potentiometer, ±π rad) -> divider + 1.65 V offset (gain 0.165) -> A0, 12-bit ADC
//           ain = (code / 4095 * 3.3 - 1.65) / 0.165                         [V, ±10]
//           a weak pull-up at the sensor input (e.g. 1 MOhm to +15 V, negligible against the
//           1 kOhm pot) drives an open wiper or an unplugged sensor past the top of the range
//           (A0's clamp holds 3.3 V, code 4095), so it reads as a sensor fault (below)
//   command MCP4922 12-bit SPI DAC, Vref 4.096 V, channel A -> level shifter (Vout - 2.048) * 4.8828
//           code = 2048 + volts * 204.8, clamped to 0..4095; 0 V = code 2048   [V, ±10]
//   ENABLE  pin 2 drives the relay (or the amplifier's enable input) in series with the command;
//           a pull-down keeps it off at power-up, when the MCP4922's 0 V output would be -10 V.
//           It is on only after Start while the watchdog holds and the sensor reads, off on Stop,
//           watchdog or sensor fault.
//
// Behaviour (the same as hardware/device.py):
//   Hello    -> Info (period and watchdog taken from the Hello)
//   Start    -> tick counter to 0, watchdog cleared, output 0 V, relay on, a Sample every period
//   Command  -> applied to the DAC on arrival (while started and the watchdog holds)
//   Stop     -> output 0 V, relay off, streaming off, Status answered
//   watchdog -> no valid Command for watchdog_ms: output 0 V, relay off, Fault sent, WATCHDOG
//               latched in every Sample until the next Start
//   sensor   -> the ADC within one code of a rail (code <= 1 or >= 4094) for SENSOR_FAULT_SAMPLES
//               samples in a row (past the potentiometer's range, open wiper, unplugged): output
//               0 V, relay off, Fault F_SENSOR sent, SENSOR_FAULT latched until the next Start
#include <SPI.h>

#include "protocol.h"

using namespace srarm;

static const int PIN_ADC = A0;
static const int PIN_DAC_CS = 10;
static const int PIN_ENABLE = 2;
static const float FULL_SCALE = 10.0f;
static const uint32_t SENSOR_FAULT_SAMPLES = 20;  // hardware/device.py SENSOR_FAULT_SAMPLES
static const uint16_t WATCHDOG_MS_MAX = 500;      // hardware/protocol.py WATCHDOG_MS_MAX: a longer Hello is held to it

static IntervalTimer timer;
static volatile uint32_t ticks_due = 0;     // incremented by the timer interrupt
static uint32_t ticks_done = 0;

static uint32_t period_us = 1000;
static uint16_t watchdog_ms = 50;
static bool started = false, watchdog_tripped = false, sensor_fault = false, rx_error = false, late = false;
static uint32_t rail_run = 0;  // consecutive samples at an ADC rail
static int32_t tick = -1;
static uint32_t cmd_tick = NO_TICK, since_command = 0, rx_errors = 0;
static int32_t last_rx_seq = -1;
static float output = 0.0f;
static uint16_t tx_seq = 0;
static Splitter splitter;

static void on_timer() { ticks_due++; }

static void dac_write(float volts) {
  float v = volts != volts ? 0.0f : (volts < -FULL_SCALE ? -FULL_SCALE : (volts > FULL_SCALE ? FULL_SCALE : volts));
  int code = (int)lroundf(2048.0f + v * 204.8f);
  code = code < 0 ? 0 : (code > 4095 ? 4095 : code);
  SPI.beginTransaction(SPISettings(20000000, MSBFIRST, SPI_MODE0));
  digitalWriteFast(PIN_DAC_CS, LOW);
  SPI.transfer16(0x3000 | (uint16_t)code);  // channel A, buffered, gain 1x, active
  digitalWriteFast(PIN_DAC_CS, HIGH);
  SPI.endTransaction();
  output = v;
}

static void set_enabled(bool on) { digitalWriteFast(PIN_ENABLE, on ? HIGH : LOW); }

static int adc_code = 2048;  // the last raw reading
static float adc_read() {
  adc_code = analogRead(PIN_ADC);
  return ((float)adc_code / 4095.0f * 3.3f - 1.65f) / 0.165f;
}

static bool enabled() { return started && !watchdog_tripped && !sensor_fault; }

static void send(Message& m) {
  uint8_t wire[MAX_WIRE];
  m.seq = tx_seq++;
  size_t n = encode(m, wire);
  if ((size_t)Serial.availableForWrite() >= n) Serial.write(wire, n);  // never block the loop
}

static uint8_t flags() {
  uint8_t f = 0;
  if (enabled()) f |= OUTPUT_ENABLED;
  if (watchdog_tripped) f |= WATCHDOG;
  if (sensor_fault) f |= SENSOR_FAULT;
  if (late) f |= COMMAND_LATE;
  if (rx_error) f |= RX_ERROR;
  return f;
}

static void send_sample(uint8_t type, float ain, uint8_t extra_flags) {
  Message m;
  m.type = type;
  m.sample = {(uint32_t)(tick < 0 ? 0 : tick), ain, output, cmd_tick, (uint8_t)(flags() | extra_flags),
              (uint16_t)(rx_errors > 0xFFFF ? 0xFFFF : rx_errors)};
  send(m);
}

static float last_ain = 0.0f;

static void handle(const Message& m) {
  switch (m.type) {
    case HELLO: {
      if (m.hello.period_us) period_us = m.hello.period_us;
      if (m.hello.watchdog_ms) watchdog_ms = m.hello.watchdog_ms < WATCHDOG_MS_MAX ? m.hello.watchdog_ms : WATCHDOG_MS_MAX;
      timer.update(period_us);
      Message r;
      r.type = INFO;
      r.info = {1, 0, period_us, watchdog_ms, 12, 12, (uint16_t)(FULL_SCALE * 1000)};
      send(r);
      break;
    }
    case START:
      started = true; watchdog_tripped = false; sensor_fault = false; rail_run = 0;
      tick = -1; cmd_tick = NO_TICK; since_command = 0;
      dac_write(0.0f); set_enabled(true);
      noInterrupts(); ticks_done = ticks_due; interrupts();
      break;
    case STOP:
      started = false; dac_write(0.0f); set_enabled(false); cmd_tick = NO_TICK;
      send_sample(STATUS, last_ain, 0);
      break;
    case COMMAND:
      if (enabled()) { dac_write(m.command.volts); cmd_tick = m.command.for_tick; since_command = 0; }
      break;
    default: break;  // device -> host types are ignored
  }
}

static void receive() {
  while (Serial.available()) {
    size_t n = splitter.push((uint8_t)Serial.read());
    if (!n) continue;
    uint8_t payload[MAX_PAYLOAD];
    int len = unframe(splitter.buf, n, payload);
    Message m;
    int err = len < 0 ? len : decode(payload, (size_t)len, &m);
    if (err < 0) {
      rx_errors++; rx_error = true;
      if (err == E_VERSION) { Message f; f.type = FAULT; f.fault = {F_BAD_VERSION, (uint32_t)(tick < 0 ? 0 : tick)}; send(f); }
      continue;
    }
    if (last_rx_seq >= 0) {
      uint16_t gap = (uint16_t)(m.seq - (uint16_t)last_rx_seq - 1);
      if (gap && gap < 0x8000) { rx_errors += gap; rx_error = true; }
    }
    last_rx_seq = m.seq;
    handle(m);
  }
}

static void on_tick(uint32_t skipped) {
  if (!started) return;
  tick += 1 + skipped;
  since_command += 1 + skipped;
  late = tick > 0 && cmd_tick != (uint32_t)(tick - 1);
  if (!watchdog_tripped && since_command * period_us > (uint32_t)watchdog_ms * 1000u) {
    watchdog_tripped = true;
    dac_write(0.0f);
    set_enabled(false);
    Message f;
    f.type = FAULT;
    f.fault = {F_WATCHDOG, (uint32_t)tick};
    send(f);
  }
  last_ain = adc_read();
  rail_run = (adc_code <= 1 || adc_code >= 4094) ? rail_run + 1 : 0;
  if (!sensor_fault && rail_run >= SENSOR_FAULT_SAMPLES) {
    sensor_fault = true;
    dac_write(0.0f);
    set_enabled(false);
    Message f;
    f.type = FAULT;
    f.fault = {F_SENSOR, (uint32_t)tick};
    send(f);
  }
  send_sample(SAMPLE, last_ain, skipped ? OVERRUN : 0);
  rx_error = false;
}

void setup() {
  pinMode(PIN_ENABLE, OUTPUT);
  set_enabled(false);
  pinMode(PIN_DAC_CS, OUTPUT);
  digitalWriteFast(PIN_DAC_CS, HIGH);
  SPI.begin();
  dac_write(0.0f);
  analogReadResolution(12);
  analogReadAveraging(4);
  Serial.begin(2000000);
  timer.begin(on_timer, period_us);
}

void loop() {
  receive();
  noInterrupts();
  uint32_t due = ticks_due;
  interrupts();
  if (due != ticks_done) {
    uint32_t skipped = due - ticks_done - 1;  // ticks the loop itself was too slow for
    ticks_done = due;
    on_tick(skipped);
  }
}
