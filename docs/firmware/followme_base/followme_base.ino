// followme_base: reference firmware for the chair's motor controller (docs/hardware.md).
//
// Speaks app/devices/base_protocol.py on the USB serial port (115200 8N1):
//   host -> here:  $FMV,<seq>,<v_mm_s>,<w_mrad_s>*CS   velocity command, 50 Hz
//                  $FMH,<seq>*CS                        heartbeat
//   here -> host:  $FMA,<seq>,<left_mm_s>,<right_mm_s>,<status>*CS   one per command/heartbeat
//                  $FMJ,<x_permille>,<y_permille>,<buttons>*CS        the chair's joystick, 50 Hz
//                  $FMB,1,<firmware>*CS                               after reset / after a timeout
// CS: XOR of the bytes between '$' and '*', two upper-case hex digits.
//
// Safety, in this order: the e-stop loop (normally closed to ground) open or cut cuts the outputs and
// stays latched until the host sends a zero command; no accepted command or heartbeat for TIMEOUT_MS
// stops the chair; every output change is ramped (ACCEL up, DECEL down), so nothing jumps after an
// e-stop or a timeout; a command outside the limits is clipped. Written for an Arduino-class board
// (Uno, Nano, Micro; ESP32 with its ADC set to 10 bits) with two PWM motor drivers (PWM + direction
// pins) and quadrature encoders on interrupt pins. Adapt the pins, the scale factors and the driver
// interface to your chair; test with the wheels off the ground first. The e-stop is also what the
// motor drivers' own enable line should be wired to, so that it stops the wheels without software.

#include <Arduino.h>

// ---- the chair ------------------------------------------------------------------------------
const float TRACK_M = 0.55f;            // between the drive wheels
const float WHEEL_MM_PER_TICK = 0.50f;  // encoder resolution at the wheel
const int   V_MAX_MM_S = 1200;          // the host's safety layer limits too: defence in depth
const int   W_MAX_MRAD_S = 1500;
const float DECEL_MM_S2 = 1500.0f;
const float ACCEL_MM_S2 = 1000.0f;
const unsigned long TIMEOUT_MS = 200;

// ---- pins -----------------------------------------------------------------------------------
const int PIN_PWM_L = 5, PIN_DIR_L = 4, PIN_PWM_R = 6, PIN_DIR_R = 7;
const int PIN_ENC_L = 2, PIN_ENC_R = 3;      // interrupt pins (a second channel gives direction)
const int PIN_ENC_L_B = 8, PIN_ENC_R_B = 9;
const int PIN_ESTOP = 10;                     // the normally closed loop to ground: HIGH = pressed or cut
const int PIN_JOY_X = A0, PIN_JOY_Y = A1;    // the chair's joystick, centred at mid-scale

const uint8_t STATUS_TIMEOUT = 1, STATUS_ESTOP = 2, STATUS_FAULT = 4;

volatile long encL = 0, encR = 0;
void onEncL() { encL += digitalRead(PIN_ENC_L_B) ? -1 : 1; }
void onEncR() { encR += digitalRead(PIN_ENC_R_B) ? 1 : -1; }

char line[64];
uint8_t lineLen = 0;
long lastSeq = -1;
unsigned long lastSentenceMs = 0;
bool timedOut = true;
bool timeoutUnreported = false;   // said once, in the next acknowledgement
bool estopLatched = false;        // released only by a zero command after the button is back
float targetL = 0, targetR = 0, outL = 0, outR = 0;   // wheel speeds, mm/s
float measuredL = 0, measuredR = 0;
unsigned long lastControlMs = 0, lastJoystickMs = 0;
long lastEncL = 0, lastEncR = 0;

uint8_t xorOf(const char* s, uint8_t n) { uint8_t c = 0; for (uint8_t i = 0; i < n; i++) c ^= s[i]; return c; }

void send(const char* body) {              // body without '$' and '*CS'
  char out[72];
  int n = snprintf(out, sizeof out, "$%s*%02X\r\n", body, xorOf(body, strlen(body)));
  if (Serial.availableForWrite() >= n) Serial.print(out);  // never block: a stalled host drops replies
}

void hello() { send("FMB,1,followme_base-ref"); }

bool estopInput() { return digitalRead(PIN_ESTOP) == HIGH; }

void ack(long seq) {
  char body[48];
  uint8_t status = (timeoutUnreported ? STATUS_TIMEOUT : 0) | (estopLatched ? STATUS_ESTOP : 0);
  timeoutUnreported = false;
  snprintf(body, sizeof body, "FMA,%ld,%d,%d,%u", seq, (int)measuredL, (int)measuredR, status);
  send(body);
}

bool newer(long seq, long than) { long d = (seq - than + 65536) % 65536; return than < 0 || (d > 0 && d < 32768); }

// Returns true for a valid sentence; fills kind and up to 3 integer fields.
bool parse(char* s, char& kind, long* f, uint8_t& n) {
  char* star = strrchr(s, '*');
  if (s[0] != '$' || s[1] != 'F' || s[2] != 'M' || !star || strlen(star) < 3) return false;
  char hex[3] = {star[1], star[2], 0};
  if (strtol(hex, nullptr, 16) != xorOf(s + 1, star - s - 1)) return false;
  *star = 0;
  kind = s[3];
  n = 0;
  for (char* p = strchr(s, ','); p && n < 3; p = strchr(p + 1, ',')) f[n++] = atol(p + 1);
  return true;
}

void onSentence(char* s) {
  char kind; long f[3]; uint8_t n;
  if (!parse(s, kind, f, n) || n < 1) return;
  if (kind == 'V' && (n != 3 || !newer(f[0], lastSeq))) return;  // late and old: ignored, feeds nothing
  if (kind != 'V' && kind != 'H') return;
  lastSentenceMs = millis();                      // only an accepted command or heartbeat feeds it
  if (timedOut) { timedOut = false; hello(); }
  lastSeq = f[0];
  if (kind == 'V') {
    long v = constrain(f[1], -V_MAX_MM_S / 4, V_MAX_MM_S);
    long w = constrain(f[2], -W_MAX_MRAD_S, W_MAX_MRAD_S);
    if (estopLatched && v == 0 && w == 0 && !estopInput()) estopLatched = false;  // the host said stop
    float half = 0.5f * TRACK_M * w;              // mrad/s * m = mm/s
    targetL = v - half;
    targetR = v + half;
  } else {
    targetL = targetR = 0;                        // a heartbeat: alive, hold still
  }
  ack(f[0]);
}

void drive(int pwmPin, int dirPin, float mmPerS) {
  digitalWrite(dirPin, mmPerS >= 0 ? HIGH : LOW);
  analogWrite(pwmPin, (int)constrain(fabs(mmPerS) * 255.0f / V_MAX_MM_S, 0, 255));  // open loop: tune
}

// Towards `to`, at most ACCEL away from zero and DECEL towards it, per control period of dt seconds.
float ramp(float from, float to, float dt) {
  bool speedingUp = fabs(to) > fabs(from) && (to >= 0) == (from >= 0);
  float step = (speedingUp ? ACCEL_MM_S2 : DECEL_MM_S2) * dt;
  return to > from ? min(to, from + step) : max(to, from - step);
}

void setup() {
#if defined(ARDUINO_ARCH_ESP32)
  analogReadResolution(10);                      // the joystick mapping below expects 0..1023
#endif
  Serial.begin(115200);
  pinMode(PIN_PWM_L, OUTPUT); pinMode(PIN_DIR_L, OUTPUT); pinMode(PIN_PWM_R, OUTPUT); pinMode(PIN_DIR_R, OUTPUT);
  pinMode(PIN_ENC_L_B, INPUT_PULLUP); pinMode(PIN_ENC_R_B, INPUT_PULLUP); pinMode(PIN_ESTOP, INPUT_PULLUP);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_L), onEncL, RISING);
  attachInterrupt(digitalPinToInterrupt(PIN_ENC_R), onEncR, RISING);
  hello();
}

void loop() {
  while (Serial.available()) {
    char c = Serial.read();
    if (c == '\n' || c == '\r') { if (lineLen) { line[lineLen] = 0; onSentence(line); } lineLen = 0; }
    else if (lineLen < sizeof line - 1) line[lineLen++] = c;
    else lineLen = 0;                            // too long: noise, start again
  }
  unsigned long now = millis();
  if (!timedOut && now - lastSentenceMs > TIMEOUT_MS) {
    timedOut = true;
    timeoutUnreported = true;
    lastSeq = -1;                                // a restarted host counts from anywhere
    targetL = targetR = 0;
  }
  if (estopInput()) estopLatched = true;
  if (now - lastControlMs >= 10) {               // 100 Hz: measure, ramp, drive
    float dt = (now - lastControlMs) / 1000.0f;
    lastControlMs = now;
    noInterrupts(); long l = encL, r = encR; interrupts();
    measuredL = (l - lastEncL) * WHEEL_MM_PER_TICK / dt;
    measuredR = (r - lastEncR) * WHEEL_MM_PER_TICK / dt;
    lastEncL = l; lastEncR = r;
    if (estopLatched) { outL = outR = 0; }       // cut at once; back only through the ramp
    else {
      outL = ramp(outL, targetL, dt);
      outR = ramp(outR, targetR, dt);
    }
    drive(PIN_PWM_L, PIN_DIR_L, outL);
    drive(PIN_PWM_R, PIN_DIR_R, outR);
  }
  if (now - lastJoystickMs >= 20) {              // 50 Hz: the chair's own joystick
    lastJoystickMs = now;
    char body[40];
    int x = map(analogRead(PIN_JOY_Y), 0, 1023, -1000, 1000);   // stick forward = x (chair frame)
    int y = map(analogRead(PIN_JOY_X), 0, 1023, 1000, -1000);   // stick left = +y
    snprintf(body, sizeof body, "FMJ,%d,%d,0", x, y);
    send(body);
  }
}
