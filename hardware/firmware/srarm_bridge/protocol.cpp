// See protocol.h. Kept in step with hardware/framing.py and hardware/protocol.py.
#include "protocol.h"

#include <string.h>

namespace srarm {

uint16_t crc16(const uint8_t* data, size_t n, uint16_t crc) {
  for (size_t i = 0; i < n; ++i) {
    crc ^= (uint16_t)data[i] << 8;
    for (int b = 0; b < 8; ++b) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
  return crc;
}

size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out) {
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  out[0] = 0;
  for (size_t i = 0; i < n; ++i) {
    if (code == 0xFF) {  // a full block closes only when more data follows (canonical COBS)
      out[code_at] = code; code_at = o++; out[code_at] = 0; code = 1;
    }
    if (in[i] == 0) {
      out[code_at] = code; code_at = o++; out[code_at] = 0; code = 1;
    } else {
      out[o++] = in[i]; ++code;
    }
  }
  out[code_at] = code;
  return o;
}

int cobs_decode(const uint8_t* in, size_t n, uint8_t* out) {
  size_t i = 0, o = 0;
  while (i < n) {
    uint8_t code = in[i];
    if (code == 0 || i + code > n) return E_COBS;
    for (size_t j = i + 1; j < i + code; ++j) {
      if (in[j] == 0) return E_COBS;
      out[o++] = in[j];
    }
    i += code;
    if (code != 0xFF && i < n) out[o++] = 0;
  }
  return (int)o;
}

size_t frame(const uint8_t* payload, size_t n, uint8_t* wire) {
  uint8_t tmp[MAX_PAYLOAD + 2];
  memcpy(tmp, payload, n);
  uint16_t crc = crc16(payload, n);
  tmp[n] = (uint8_t)(crc & 0xFF);
  tmp[n + 1] = (uint8_t)(crc >> 8);
  size_t len = cobs_encode(tmp, n + 2, wire);
  wire[len] = 0;
  return len + 1;
}

int unframe(const uint8_t* chunk, size_t n, uint8_t* payload) {
  if (n < 3) return E_SHORT;
  if (n > MAX_PAYLOAD + 4) return E_LONG;
  uint8_t raw[MAX_PAYLOAD + 4];
  int len = cobs_decode(chunk, n, raw);
  if (len < 0) return len;
  if (len < 2) return E_SHORT;
  uint16_t got = (uint16_t)(raw[len - 2] | (raw[len - 1] << 8));
  if (got != crc16(raw, (size_t)len - 2)) return E_CRC;
  memcpy(payload, raw, (size_t)len - 2);
  return len - 2;
}

// -- little-endian packing ------------------------------------------------------------------
static void put8(uint8_t*& p, uint8_t v) { *p++ = v; }
static void put16(uint8_t*& p, uint16_t v) { *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); }
static void put32(uint8_t*& p, uint32_t v) { for (int i = 0; i < 4; ++i) *p++ = (uint8_t)(v >> (8 * i)); }
static void putf(uint8_t*& p, float v) { uint32_t u; memcpy(&u, &v, 4); put32(p, u); }
static uint8_t get8(const uint8_t*& p) { return *p++; }
static uint16_t get16(const uint8_t*& p) { uint16_t v = (uint16_t)(p[0] | (p[1] << 8)); p += 2; return v; }
static uint32_t get32(const uint8_t*& p) {
  uint32_t v = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
  p += 4; return v;
}
static float getf(const uint8_t*& p) { uint32_t u = get32(p); float v; memcpy(&v, &u, 4); return v; }

size_t body_size(uint8_t type) {
  switch (type) {
    case HELLO: return 6;
    case START: case STOP: return 0;
    case COMMAND: return 8;
    case INFO: return 12;
    case SAMPLE: case STATUS: return 19;
    case FAULT: return 5;
    default: return 0xFFFF;
  }
}

size_t encode(const Message& m, uint8_t* wire) {
  uint8_t payload[MAX_PAYLOAD];
  uint8_t* p = payload;
  put8(p, VERSION); put8(p, m.type); put16(p, m.seq);
  switch (m.type) {
    case HELLO: put32(p, m.hello.period_us); put16(p, m.hello.watchdog_ms); break;
    case COMMAND: put32(p, m.command.for_tick); putf(p, m.command.volts); break;
    case INFO:
      put8(p, m.info.fw_major); put8(p, m.info.fw_minor); put32(p, m.info.period_us);
      put16(p, m.info.watchdog_ms); put8(p, m.info.adc_bits); put8(p, m.info.dac_bits);
      put16(p, m.info.full_scale_mv); break;
    case SAMPLE: case STATUS:
      put32(p, m.sample.tick); putf(p, m.sample.ain); putf(p, m.sample.aout); put32(p, m.sample.cmd_tick);
      put8(p, m.sample.flags); put16(p, m.sample.rx_errors); break;
    case FAULT: put8(p, m.fault.code); put32(p, m.fault.tick); break;
    default: break;  // START, STOP: no body
  }
  return frame(payload, (size_t)(p - payload), wire);
}

int decode(const uint8_t* payload, size_t n, Message* m) {
  if (n < 4) return E_SHORT;
  const uint8_t* p = payload;
  if (get8(p) != VERSION) return E_VERSION;
  m->type = get8(p);
  m->seq = get16(p);
  size_t want = body_size(m->type);
  if (want == 0xFFFF) return E_TYPE;
  if (n - 4 != want) return E_LENGTH;
  switch (m->type) {
    case HELLO: m->hello.period_us = get32(p); m->hello.watchdog_ms = get16(p); break;
    case COMMAND: m->command.for_tick = get32(p); m->command.volts = getf(p); break;
    case INFO:
      m->info.fw_major = get8(p); m->info.fw_minor = get8(p); m->info.period_us = get32(p);
      m->info.watchdog_ms = get16(p); m->info.adc_bits = get8(p); m->info.dac_bits = get8(p);
      m->info.full_scale_mv = get16(p); break;
    case SAMPLE: case STATUS:
      m->sample.tick = get32(p); m->sample.ain = getf(p); m->sample.aout = getf(p);
      m->sample.cmd_tick = get32(p); m->sample.flags = get8(p); m->sample.rx_errors = get16(p); break;
    case FAULT: m->fault.code = get8(p); m->fault.tick = get32(p); break;
    default: break;
  }
  return 0;
}

size_t Splitter::push(uint8_t b) {
  if (b == 0) {
    size_t n = skip ? 0 : len;
    len = 0; skip = false;
    return n;
  }
  if (len >= sizeof(buf)) { skip = true; len = 0; }
  if (!skip) buf[len++] = b;
  return 0;
}

}  // namespace srarm
