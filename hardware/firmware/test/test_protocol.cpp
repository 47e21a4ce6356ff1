// Host-side test of the firmware's protocol code against ../protocol_vectors.txt.
//   g++ -std=c++11 -Wall -Wextra -Werror -I../srarm_bridge ../srarm_bridge/protocol.cpp test_protocol.cpp -o t
//   ./t ../protocol_vectors.txt        (prints "N passed, 0 failed"; exit status 1 on a failure)
// tests/test_hw_protocol.py builds and runs it when g++ is present.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "protocol.h"

using namespace srarm;

static std::vector<uint8_t> unhex(const std::string& s) {
  std::vector<uint8_t> out;
  if (s == "-") return out;
  for (size_t i = 0; i + 1 < s.size(); i += 2) out.push_back((uint8_t)strtoul(s.substr(i, 2).c_str(), nullptr, 16));
  return out;
}

static std::string hex(const uint8_t* p, size_t n) {
  std::string s;
  char b[3];
  for (size_t i = 0; i < n; ++i) { snprintf(b, sizeof b, "%02x", p[i]); s += b; }
  return s;
}

static int passed = 0, failed = 0;
static void check(bool ok, const std::string& what) {
  if (ok) { ++passed; } else { ++failed; fprintf(stderr, "FAIL: %s\n", what.c_str()); }
}

static uint8_t type_of(const std::string& name) {
  static const std::map<std::string, uint8_t> t = {{"Hello", HELLO}, {"Start", START}, {"Stop", STOP},
      {"Command", COMMAND}, {"Info", INFO}, {"Sample", SAMPLE}, {"Status", STATUS}, {"Fault", FAULT}};
  return t.at(name);
}

static bool build(const std::string& name, std::map<std::string, std::string>& f, Message& m) {
  m = Message();
  m.type = type_of(name);
  m.seq = (uint16_t)std::stoul(f["seq"]);
  auto u = [&](const char* k) { return (uint32_t)std::stoul(f.at(k)); };
  auto fl = [&](const char* k) { return std::stof(f.at(k)); };
  switch (m.type) {
    case HELLO: m.hello = {u("period_us"), (uint16_t)u("watchdog_ms")}; break;
    case COMMAND: m.command = {u("for_tick"), fl("volts")}; break;
    case INFO: m.info = {(uint8_t)u("fw_major"), (uint8_t)u("fw_minor"), u("period_us"), (uint16_t)u("watchdog_ms"),
                         (uint8_t)u("adc_bits"), (uint8_t)u("dac_bits"), (uint16_t)u("full_scale_mv")}; break;
    case SAMPLE: case STATUS:
      m.sample = {u("tick"), fl("ain"), fl("aout"), u("cmd_tick"), (uint8_t)u("flags"), (uint16_t)u("rx_errors")}; break;
    case FAULT: m.fault = {(uint8_t)u("code"), u("tick")}; break;
    default: break;
  }
  return true;
}

static bool same(const Message& a, const Message& b) {
  if (a.type != b.type || a.seq != b.seq) return false;
  switch (a.type) {
    case HELLO: return a.hello.period_us == b.hello.period_us && a.hello.watchdog_ms == b.hello.watchdog_ms;
    case COMMAND: return a.command.for_tick == b.command.for_tick && a.command.volts == b.command.volts;
    case INFO: return a.info.period_us == b.info.period_us && a.info.full_scale_mv == b.info.full_scale_mv &&
                      a.info.fw_major == b.info.fw_major && a.info.adc_bits == b.info.adc_bits;
    case SAMPLE: case STATUS:
      return a.sample.tick == b.sample.tick && a.sample.ain == b.sample.ain && a.sample.aout == b.sample.aout &&
             a.sample.cmd_tick == b.sample.cmd_tick && a.sample.flags == b.sample.flags &&
             a.sample.rx_errors == b.sample.rx_errors;
    case FAULT: return a.fault.code == b.fault.code && a.fault.tick == b.fault.tick;
    default: return true;
  }
}

int main(int argc, char** argv) {
  std::ifstream in(argc > 1 ? argv[1] : "../protocol_vectors.txt");
  if (!in) { fprintf(stderr, "cannot open the vectors file\n"); return 2; }
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    std::string kind;
    ss >> kind;
    if (kind == "crc") {
      std::string data, want;
      ss >> data >> want;
      auto d = unhex(data);
      check(crc16(d.data(), d.size()) == (uint16_t)strtoul(want.c_str(), nullptr, 16), "crc " + data);
    } else if (kind == "cobs") {
      std::string raw, enc;
      ss >> raw >> enc;
      auto r = unhex(raw), e = unhex(enc);
      std::vector<uint8_t> out(r.size() + r.size() / 254 + 2), back(r.size() + 2);
      size_t n = cobs_encode(r.data(), r.size(), out.data());
      check(hex(out.data(), n) == enc, "cobs encode " + raw.substr(0, 16));
      int m = cobs_decode(e.data(), e.size(), back.data());
      check(m == (int)r.size() && hex(back.data(), (size_t)m) == raw, "cobs decode " + enc.substr(0, 16));
    } else if (kind == "frame") {
      std::string name, tok;
      ss >> name;
      std::map<std::string, std::string> f;
      while (ss >> tok) { auto eq = tok.find('='); f[tok.substr(0, eq)] = tok.substr(eq + 1); }
      Message m;
      build(name, f, m);
      uint8_t wire[MAX_WIRE];
      size_t n = encode(m, wire);
      check(hex(wire, n) == f["wire"], "encode " + name + " seq=" + f["seq"]);
      auto w = unhex(f["wire"]);
      Splitter sp;
      size_t chunk = 0;
      for (uint8_t b : w) chunk = sp.push(b);
      uint8_t payload[MAX_PAYLOAD];
      int len = unframe(sp.buf, chunk, payload);
      Message d;
      check(len > 0 && decode(payload, (size_t)len, &d) == 0 && same(d, m), "decode " + name + " seq=" + f["seq"]);
      // every single-bit flip of the chunk is rejected
      bool all_rejected = true;
      for (size_t bit = 0; bit < chunk * 8; ++bit) {
        std::vector<uint8_t> c(sp.buf, sp.buf + chunk);
        c[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        int l = unframe(c.data(), c.size(), payload);
        Message x;
        if (l >= 0 && decode(payload, (size_t)l, &x) == 0) all_rejected = false;
      }
      check(all_rejected, "bit flips rejected " + name);
    }
  }
  // a wrong version is refused
  uint8_t bad[] = {2, START, 0, 0};
  Message x;
  check(decode(bad, sizeof bad, &x) == E_VERSION, "version refused");
  printf("%d passed, %d failed\n", passed, failed);
  return failed ? 1 : 0;
}
