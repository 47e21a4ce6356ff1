// srarm_bridge.ino run on a host, against arduino_stub/, driven by a script on stdin:
//   rx HEX        bytes arrive from the host (then one loop() pass)
//   tick CODE N   the ADC reads CODE; the timer fires N times; one loop() pass
// After each line it prints "tx HEX" (what the sketch wrote, possibly nothing) and
// "enable 0|1" (pin 2). tests/test_hw_protocol.py runs the same script through
// hardware/device.py and compares the two, message for message.
//   g++ -std=c++11 -Iarduino_stub -I../srarm_bridge ../srarm_bridge/protocol.cpp sketch_host.cpp -o sketch_host
#include <cstdio>
#include <cstdlib>
#include <string>

#include "Arduino.h"

int stub_adc = 2048;
std::string stub_rx, stub_tx;
int stub_enable = 0;

#include "../srarm_bridge/srarm_bridge.ino"

int main() {
  setup();
  char line[8192];
  while (fgets(line, sizeof line, stdin)) {
    std::string s(line);
    if (s.compare(0, 3, "rx ") == 0) {
      for (size_t i = 3; i + 1 < s.size() && s[i] != '\n'; i += 2)
        stub_rx.push_back((char)strtoul(s.substr(i, 2).c_str(), nullptr, 16));
    } else if (s.compare(0, 5, "tick ") == 0) {
      int code = 0, n = 1;
      sscanf(s.c_str() + 5, "%d %d", &code, &n);
      stub_adc = code;
      for (int i = 0; i < n; ++i) on_timer();
    }
    loop();
    printf("tx ");
    for (unsigned char c : stub_tx) printf("%02x", c);
    printf("\nenable %d\n", stub_enable);
    stub_tx.clear();
  }
  return 0;
}
