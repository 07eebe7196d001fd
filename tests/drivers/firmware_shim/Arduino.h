// Host build of an Arduino sketch for tests: a tiny Arduino core on stdio with a simulated clock.
// Serial input is the text given on stdin (read once at start); Serial output goes to stdout.
// millis() advances by one per loop(); analogRead(pin) returns the value given on the command
// line for that channel (argv[2 + pin - A0]); argv[1] is how many milliseconds to run.
#pragma once
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <string>

#define A0 14
#define A1 15
#define A2 16
#define A3 17
#define DEFAULT 1

namespace shim {
inline unsigned long now_ms = 0;
inline std::string input;
inline size_t input_pos = 0;
inline int analog[8] = {0};
}

inline unsigned long millis() { return shim::now_ms; }
inline void analogReference(int) {}
inline int analogRead(uint8_t pin) { return shim::analog[pin - A0]; }

struct ShimSerial {
  void begin(long) {}
  int available() { return (int)(shim::input.size() - shim::input_pos); }
  int read() { return available() > 0 ? (unsigned char)shim::input[shim::input_pos++] : -1; }
  size_t write(const uint8_t *b, size_t n) { return fwrite(b, 1, n, stdout); }
};
inline ShimSerial Serial;

void setup();
void loop();

int main(int argc, char **argv) {
  unsigned long run_ms = argc > 1 ? strtoul(argv[1], nullptr, 10) : 1000;
  for (int i = 2; i < argc && i < 10; i++) shim::analog[i - 2] = atoi(argv[i]);
  int ch;
  while ((ch = getchar()) != EOF) shim::input.push_back((char)ch);
  setup();
  for (shim::now_ms = 0; shim::now_ms < run_ms; shim::now_ms++) loop();
  return 0;
}
