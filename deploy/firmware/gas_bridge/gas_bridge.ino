// gas_bridge: samples MOS gas sensor load-resistor voltages and prints them for swarmd.
//
// Protocol (docs/hardware.md, "Gas ADC bridge"; host side: drivers/gas/protocol.py):
//   device -> host, one line per sample set, NMEA style, XOR checksum of the bytes between $ and *:
//     $GAS,<seq>,<ms>,<full>,<vref_mv>,<c0>,...,<cN-1>*HH\r\n
//     $ID,gas_bridge,<firmware>,<channels>,<rate_hz>*HH\r\n     (reply to ID)
//     $OK,<command>*HH\r\n   $ERR,<reason>*HH\r\n
//   host -> device, LF-terminated: ID | RATE <1..50> | STOP | GO
//
// Wiring (per channel): Vc (5 V) -- sensor Rs -- ADC pin -- RL -- GND, so the pin reads the
// voltage across RL and Rs = RL * (Vc - Vout) / Vout. The AVR ADC is referenced to the same 5 V
// (DEFAULT reference), so the reading is ratiometric: supply drift cancels out.
//   A0: Figaro TGS2620 (pins 2/3), RL = 10 kOhm; heater pins 1/4 straight on 5 V (42 mA).
//   A1: e2v MiCS-5521, RL = 100 kOhm; heater from 5 V through an 82 Ohm series resistor
//       (about 2.4 V / 32 mA on the heater). Never put 5 V directly across the MiCS heater.
// Set VREF_MV to the measured 5 V rail for absolute voltages (ratios do not depend on it).
// Tested target: Arduino Uno / Nano (ATmega328P, 10-bit ADC). 115200 baud, 8N1.

#include <Arduino.h>

static const char FIRMWARE[] = "1.0";
static const uint8_t PINS[] = {A0, A1};
static const uint8_t CHANNELS = sizeof(PINS) / sizeof(PINS[0]);
static const uint16_t FULL_SCALE = 1023;
static const uint16_t VREF_MV = 5000;
static const uint8_t OVERSAMPLE = 16;  // average 16 conversions per reading (about 1.8 ms per channel)

static uint16_t rateHz = 10;
static bool streaming = true;
static uint16_t seq = 0;
static unsigned long nextMs = 0;
static char inbuf[32];
static uint8_t inlen = 0;
static char out[96];

// Append "*HH\r\n" to a '$'-started line in `out` and send it.
static void sendLine(size_t len) {
  uint8_t x = 0;
  for (size_t i = 1; i < len; i++) x ^= (uint8_t)out[i];
  static const char HEX_DIGITS[] = "0123456789ABCDEF";
  out[len++] = '*';
  out[len++] = HEX_DIGITS[x >> 4];
  out[len++] = HEX_DIGITS[x & 0x0F];
  out[len++] = '\r';
  out[len++] = '\n';
  Serial.write((const uint8_t *)out, len);
}

static void sendText(const char *kind, const char *text) {
  int n = snprintf(out, sizeof(out) - 6, "$%s,%s", kind, text);
  sendLine((size_t)n);
}

static void sendId() {
  int n = snprintf(out, sizeof(out) - 6, "$ID,gas_bridge,%s,%u,%u", FIRMWARE, CHANNELS, rateHz);
  sendLine((size_t)n);
}

static uint16_t readChannel(uint8_t pin) {
  analogRead(pin);  // discard the first conversion after switching the multiplexer
  uint32_t sum = 0;
  for (uint8_t i = 0; i < OVERSAMPLE; i++) sum += analogRead(pin);
  return (uint16_t)((sum + OVERSAMPLE / 2) / OVERSAMPLE);
}

static void sendSample() {
  int n = snprintf(out, sizeof(out) - 6, "$GAS,%u,%lu,%u,%u", seq, millis(), FULL_SCALE, VREF_MV);
  for (uint8_t c = 0; c < CHANNELS; c++) {
    n += snprintf(out + n, sizeof(out) - 6 - n, ",%u", readChannel(PINS[c]));
  }
  sendLine((size_t)n);
  seq++;  // wraps at 65536, as the host expects
}

static void handleCommand(char *line) {
  if (strcmp(line, "ID") == 0) {
    sendId();
  } else if (strncmp(line, "RATE ", 5) == 0) {
    long hz = atol(line + 5);
    if (hz >= 1 && hz <= 50) {
      rateHz = (uint16_t)hz;
      sendText("OK", "RATE");
    } else {
      sendText("ERR", "bad rate");
    }
  } else if (strcmp(line, "STOP") == 0) {
    streaming = false;
    sendText("OK", "STOP");
  } else if (strcmp(line, "GO") == 0) {
    streaming = true;
    sendText("OK", "GO");
  } else if (line[0] != '\0') {
    sendText("ERR", "unknown command");
  }
}

void setup() {
  Serial.begin(115200);
  analogReference(DEFAULT);
  nextMs = millis();
}

void loop() {
  while (Serial.available() > 0) {
    char ch = (char)Serial.read();
    if (ch == '\r') continue;
    if (ch == '\n') {
      inbuf[inlen] = '\0';
      handleCommand(inbuf);
      inlen = 0;
    } else if (inlen < sizeof(inbuf) - 1) {
      inbuf[inlen++] = ch;
    } else {
      inlen = 0;  // over-long command: drop it
      sendText("ERR", "line too long");
    }
  }
  unsigned long now = millis();
  if (streaming && (long)(now - nextMs) >= 0) {
    nextMs += 1000UL / rateHz;
    if ((long)(now - nextMs) > 1000L) nextMs = now;  // fell far behind: resynchronise
    sendSample();
  }
}
