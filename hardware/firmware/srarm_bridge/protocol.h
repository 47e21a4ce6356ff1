// SR-ARM serial bridge protocol, version 1: framing (COBS + CRC-16/CCITT-FALSE) and messages.
// Shared by the firmware (srarm_bridge.ino) and the host-side test (../test/test_protocol.cpp);
// the Python twin of this file is hardware/framing.py + hardware/protocol.py, and both are
// checked against ../protocol_vectors.txt. Plain C++11, no Arduino headers, no allocation.
//
// Payload = version u8 | type u8 | seq u16 | body ; little-endian, floats IEEE-754 binary32.
// Wire    = COBS(payload | crc16 little-endian) | 0x00
// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR ("123456789" -> 0x29B1).
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace srarm {

const uint8_t VERSION = 1;
const size_t MAX_PAYLOAD = 254;
const size_t MAX_WIRE = MAX_PAYLOAD + 2 + 2 + 1;  // + CRC + COBS overhead + delimiter
const uint32_t NO_TICK = 0xFFFFFFFFu;

enum Type : uint8_t {
  HELLO = 0x01, START = 0x02, STOP = 0x03, COMMAND = 0x10,
  INFO = 0x81, SAMPLE = 0x90, STATUS = 0x91, FAULT = 0xE0,
};

enum Flags : uint8_t {
  OUTPUT_ENABLED = 0x01, WATCHDOG = 0x02, COMMAND_LATE = 0x04,
  SENSOR_FAULT = 0x08, OVERRUN = 0x10, RX_ERROR = 0x20,
};

enum FaultCode : uint8_t { F_WATCHDOG = 1, F_BAD_VERSION = 2, F_BAD_MESSAGE = 3, F_SENSOR = 4, F_OVERRUN = 5 };

struct Hello { uint32_t period_us; uint16_t watchdog_ms; };
struct Command { uint32_t for_tick; float volts; };
struct Info { uint8_t fw_major, fw_minor; uint32_t period_us; uint16_t watchdog_ms;
              uint8_t adc_bits, dac_bits; uint16_t full_scale_mv; };
struct Sample { uint32_t tick; float ain, aout; uint32_t cmd_tick; uint8_t flags; uint16_t rx_errors; };
struct Fault { uint8_t code; uint32_t tick; };

struct Message {
  uint8_t type;
  uint16_t seq;
  Hello hello; Command command; Info info; Sample sample; Fault fault;  // the one `type` names
};

// Errors of decode()/unframe(), all < 0.
enum Error { E_COBS = -1, E_CRC = -2, E_SHORT = -3, E_LONG = -4, E_VERSION = -5, E_TYPE = -6, E_LENGTH = -7 };

uint16_t crc16(const uint8_t* data, size_t n, uint16_t crc = 0xFFFF);
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out);   // no delimiter; out >= n + n/254 + 1
int cobs_decode(const uint8_t* in, size_t n, uint8_t* out);      // decoded length, or E_COBS
size_t frame(const uint8_t* payload, size_t n, uint8_t* wire);   // COBS(payload+crc) + 0x00
int unframe(const uint8_t* chunk, size_t n, uint8_t* payload);   // chunk without delimiter -> length or error

size_t body_size(uint8_t type);                                  // 0xFFFF when unknown
size_t encode(const Message& m, uint8_t* wire);                  // framed bytes, ready to send
int decode(const uint8_t* payload, size_t n, Message* m);        // 0, or an Error

// Accumulates received bytes and hands out whole chunks between 0x00 delimiters.
struct Splitter {
  uint8_t buf[MAX_WIRE];
  size_t len = 0;
  bool skip = false;
  // Feed one byte; returns the chunk length when a chunk ended (chunk in buf), else 0.
  size_t push(uint8_t b);
};

}  // namespace srarm
