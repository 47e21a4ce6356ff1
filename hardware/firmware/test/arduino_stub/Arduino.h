// The few Arduino/Teensyduino calls srarm_bridge.ino makes, for running the sketch on a host
// (sketch_host.cpp): the ADC returns `stub_adc`, Serial reads `stub_rx` and appends to `stub_tx`.
#pragma once
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include <string>

#define A0 14
#define OUTPUT 1
#define HIGH 1
#define LOW 0
#define MSBFIRST 1
#define SPI_MODE0 0

extern int stub_adc;
extern std::string stub_rx, stub_tx;
extern int stub_enable;

inline void pinMode(int, int) {}
inline void digitalWriteFast(int pin, int level) { if (pin == 2) stub_enable = level; }
inline int analogRead(int) { return stub_adc; }
inline void analogReadResolution(int) {}
inline void analogReadAveraging(int) {}
inline void noInterrupts() {}
inline void interrupts() {}

struct SPISettings {
  SPISettings(uint32_t, int, int) {}
};
struct SPIClass {
  void begin() {}
  void beginTransaction(SPISettings) {}
  void endTransaction() {}
  uint16_t transfer16(uint16_t v) { return v; }
};
static SPIClass SPI;

struct SerialClass {
  void begin(long) {}
  int available() { return (int)stub_rx.size(); }
  int read() {
    int c = (uint8_t)stub_rx[0];
    stub_rx.erase(0, 1);
    return c;
  }
  int availableForWrite() { return 1 << 16; }
  size_t write(const uint8_t* p, size_t n) {
    stub_tx.append((const char*)p, n);
    return n;
  }
};
static SerialClass Serial;

struct IntervalTimer {
  bool begin(void (*)(), uint32_t) { return true; }
  void update(uint32_t) {}
};
