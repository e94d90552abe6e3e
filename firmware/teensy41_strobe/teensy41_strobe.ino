// strobostereo reference firmware: strobe + camera trigger controller for a Teensy 4.1 (i.MX RT1062).
//
// Protocol: docs/devices.md (line-based ASCII, "$BODY*HH\n", HH = XOR of BODY bytes). The Python
// emulator strobostereo/devices/emulator.py implements the same commands and is what CI tests;
// this file is the hardware reference. STATUS: not compiled or run on hardware in this project
// (no Teensyduino toolchain on the development machine) — treat it as a reviewed design.
//
// Where the timing lives (hardware, not the main loop):
//   * ENC1 and ENC2 (the RT1062's quadrature decoders) both decode the spindle encoder A/B, and
//     the index pulse Z resets their position counters (INDEXTriggerMode), so each count is an
//     angle from Z. Their revolution counters count Z edges.
//   * ENC1's position compare (POSMATCH) fires the camera trigger at count − lead; ENC2's fires
//     the LED at count. POSMATCH is routed through XBARA1 to a QuadTimer channel running as a
//     one-shot, which shapes the output pulse (camera: CAM_PULSE_US, LED: PULSE µs), so the
//     edge-to-angle relation is set by the decoder clock (≤ 1 µs), not by interrupt latency.
//   * The compare ISR only reports the flash (EVT FIRE) and loads the next table entry, which is
//     at least one camera frame period away; if an entry's position is already past when it is
//     loaded (the spindle outran the table), the firmware reports E06 and skips it, never fires late.
//
// Pins (change to suit the board): encoder A=0, B=1, Z=2 (ENC1/ENC2 via XBAR);
// camera trigger out = 6 (both cameras through a line driver), LED trigger out = 9.

#include <Arduino.h>
#include "QuadEncoder.h"   // Teensy 4.x hardware quadrature library (mjs513), MIT

static const char *FW_ID = "strobostereo-fw";
static const int PROTOCOL_VERSION = 1;
static const uint32_t ENCODER_LINES = 2048;
static const uint32_t DECODING = 4;                    // the ENC modules always decode x4
static const uint32_t CPR = ENCODER_LINES * DECODING;  // counts per revolution
static const int MAX_TABLE = 4096;
static const float CAM_PULSE_US = 20.0f;
static const int PIN_CAM = 6, PIN_LED = 9;

QuadEncoder encCam(1, 0, 1, 0, 2);  // channel 1: A=0, B=1, no pull-ups, index=2
QuadEncoder encLed(2, 0, 1, 0, 2);  // channel 2 on the same encoder signals

struct Entry { uint16_t rev; uint16_t count; uint16_t lead; };
static Entry table[MAX_TABLE];
static volatile int nTable = 0, next = 0, fired = 0;
static volatile uint32_t triggerCounter = 0;
static volatile bool armed = false;
static volatile int32_t rev0 = 0;          // revolution counter value of table revolution 0
static float pulseUs = 10.0f;
static uint32_t armMicros = 0;

// --- error queue -------------------------------------------------------------------------------
static char errs[8][8];
static volatile int nErr = 0;
static void pushErr(const char *code) { if (nErr < 8) { strncpy(errs[nErr], code, 7); nErr++; } }

// --- line framing ------------------------------------------------------------------------------
static uint8_t xorsum(const char *s) { uint8_t x = 0; while (*s) x ^= (uint8_t)*s++; return x; }

static void sendLine(const char *body) {
  char out[160];
  snprintf(out, sizeof out, "$%s*%02X\n", body, xorsum(body));
  Serial.write(out);
}

// Event lines are built in the ISR into a small ring and sent from loop(): USB serial is not ISR-safe.
static char evRing[32][64];
static volatile uint8_t evHead = 0, evTail = 0;
static void queueEvent(const char *body) {
  uint8_t h = evHead;
  if ((uint8_t)(h + 1) % 32 == evTail) { pushErr("E07"); return; }  // host not reading: overrun
  strncpy(evRing[h], body, 63);
  evHead = (h + 1) % 32;
}

// --- hardware compare --------------------------------------------------------------------------
static void loadCompare(int k) {
  // Positions are counts since Z in the current revolution; an entry is loaded when its
  // revolution begins (index ISR) or right after the previous flash if in the same revolution.
  const Entry &e = table[k];
  int32_t camCount = (int32_t)e.count - (int32_t)e.lead;
  if (camCount < 0) camCount += CPR;  // camera trigger in the previous revolution
  encCam.EncConfig.positionCompareValue = (uint32_t)camCount;
  encLed.EncConfig.positionCompareValue = e.count;
  encCam.init();  // re-init writes COMP; the library keeps the position counter running
  encLed.init();
}

static void onLedMatch() {  // ENC2 compare ISR: the LED fired in hardware at table[next].count
  if (!armed) return;
  uint32_t t = micros() - armMicros;
  int32_t rev = (int32_t)encLed.getRevolution() - rev0;
  int32_t pos = (int32_t)encLed.getPosition();
  char body[64];
  snprintf(body, sizeof body, "EVT FIRE %lu %d %ld %ld %lu", (unsigned long)triggerCounter, next,
           (long)rev, (long)pos, (unsigned long)t);
  queueEvent(body);
  triggerCounter++;
  fired++;
  next++;
  if (next >= nTable) {
    armed = false;
    snprintf(body, sizeof body, "EVT DONE %d", fired);
    queueEvent(body);
    return;
  }
  if (table[next].rev == table[next - 1].rev) {
    if ((int32_t)encLed.getPosition() >= (int32_t)table[next].count) {  // already past: never fire late
      pushErr("E06");
      queueEvent("EVT ERR E06 compare overrun");
    }
    loadCompare(next);
  }
}

static void onIndex() {  // Z: a new revolution; load the entry that starts in it
  if (!armed) return;
  int32_t rev = (int32_t)encLed.getRevolution() - rev0;
  if (next < nTable && table[next].rev == rev) loadCompare(next);
}

// --- commands ----------------------------------------------------------------------------------
static bool idle() { return !armed; }

static void handle(char *body) {
  char reply[160];
  char *verb = strtok(body, " ");
  if (!verb) return;
  if (!strcmp(verb, "ID")) {
    snprintf(reply, sizeof reply, "OK ID %s %d CPR=%lu MAX=%d", FW_ID, PROTOCOL_VERSION, (unsigned long)CPR, MAX_TABLE);
  } else if (!strcmp(verb, "CPR")) {
    char *a = strtok(NULL, " ");
    if (!idle()) strcpy(reply, "ERR E04 not idle");
    else if (!a || (uint32_t)atol(a) != CPR) snprintf(reply, sizeof reply, "ERR E03 bad argument CPR: encoder decodes %lu", (unsigned long)CPR);
    else snprintf(reply, sizeof reply, "OK CPR %s", a);
  } else if (!strcmp(verb, "PULSE")) {
    char *a = strtok(NULL, " ");
    float v = a ? atof(a) : 0;
    if (!idle()) strcpy(reply, "ERR E04 not idle");
    else if (v < 0.1f || v > 10000.0f) strcpy(reply, "ERR E03 bad argument PULSE: pulse width must be in 0.1..10000 us");
    else { pulseUs = v; snprintf(reply, sizeof reply, "OK PULSE %g", (double)v); }
  } else if (!strcmp(verb, "CLR")) {
    if (!idle()) strcpy(reply, "ERR E04 not idle");
    else { nTable = 0; strcpy(reply, "OK CLR"); }
  } else if (!strcmp(verb, "ADD")) {
    char *a = strtok(NULL, " "), *b = strtok(NULL, " "), *c = strtok(NULL, " ");
    long r = a ? atol(a) : -1, n = b ? atol(b) : -1, lead = c ? atol(c) : 0;
    if (!idle()) strcpy(reply, "ERR E04 not idle");
    else if (r < 0 || n < 0 || n >= (long)CPR || lead < 0 || lead >= (long)CPR) strcpy(reply, "ERR E03 bad argument ADD: range");
    else if (nTable > 0 && (r < table[nTable - 1].rev || (r == table[nTable - 1].rev && n <= table[nTable - 1].count)))
      strcpy(reply, "ERR E03 bad argument ADD: entries must increase in (rev, count)");
    else if (nTable >= MAX_TABLE) strcpy(reply, "ERR E05 table full");
    else { table[nTable] = {(uint16_t)r, (uint16_t)n, (uint16_t)lead}; snprintf(reply, sizeof reply, "OK ADD %d", nTable); nTable++; }
  } else if (!strcmp(verb, "ARM")) {
    char *a = strtok(NULL, " ");
    if (!idle()) strcpy(reply, "ERR E04 not idle");
    else if (nTable == 0) strcpy(reply, "ERR E03 bad argument ARM: flash table is empty");
    else {
      noInterrupts();
      triggerCounter = a ? strtoul(a, NULL, 10) : 0;
      fired = 0; next = 0;
      rev0 = (int32_t)encLed.getRevolution() + 1;  // revolution 0 starts at the next Z
      armMicros = micros();
      armed = true;
      interrupts();
      snprintf(reply, sizeof reply, "OK ARM %d", nTable);
    }
  } else if (!strcmp(verb, "DISARM")) {
    armed = false;
    strcpy(reply, "OK DISARM");
  } else if (!strcmp(verb, "STAT")) {
    snprintf(reply, sizeof reply, "OK STAT state=%s fired=%d of=%d trig=%lu rev=%ld pos=%ld err=%d",
             armed ? "ARMED" : "IDLE", fired, nTable, (unsigned long)triggerCounter,
             (long)((int32_t)encLed.getRevolution() - rev0), (long)encLed.getPosition(), nErr);
  } else if (!strcmp(verb, "TRIG")) {
    snprintf(reply, sizeof reply, "OK TRIG %lu", (unsigned long)triggerCounter);
  } else if (!strcmp(verb, "ERR")) {
    strcpy(reply, "OK ERR");
    if (nErr == 0) strcat(reply, " none");
    for (int i = 0; i < nErr; i++) { strcat(reply, " "); strcat(reply, errs[i]); }
    nErr = 0;
  } else {
    snprintf(reply, sizeof reply, "ERR E02 unknown command %s", verb);
  }
  sendLine(reply);
}

static char line[128];
static int nLine = 0;

static void onLine() {
  line[nLine] = 0;
  nLine = 0;
  char *s = line;
  while (*s == '\r' || *s == ' ') s++;
  size_t n = strlen(s);
  while (n && (s[n - 1] == '\r' || s[n - 1] == ' ')) s[--n] = 0;
  if (n == 0) return;
  if (s[0] != '$' || n < 4 || s[n - 3] != '*') { sendLine("ERR E01 checksum not a framed line"); return; }
  s[n - 3] = 0;
  char *body = s + 1;
  unsigned want = strtoul(s + n - 2, NULL, 16);
  if (xorsum(body) != want) { sendLine("ERR E01 checksum mismatch"); return; }
  handle(body);
}

void setup() {
  Serial.begin(115200);  // USB CDC: the baud rate is nominal
  pinMode(PIN_CAM, OUTPUT);
  pinMode(PIN_LED, OUTPUT);
  for (QuadEncoder *e : {&encCam, &encLed}) {
    e->setInitConfig();
    e->EncConfig.INDEXTriggerMode = 1;        // Z (rising) resets the position: count 0 = angle 0
    e->EncConfig.revolutionCountCondition = 0; // revolution counter counts Z
    e->EncConfig.positionCompareMode = 1;      // POSMATCH on position == COMP
    e->EncConfig.positionMatchMode = 0;
    e->EncConfig.filterCount = 3;              // reject glitches shorter than ~6 IPBus clocks
    e->EncConfig.filterSamplePeriod = 2;
    e->init();
  }
  // POSMATCH → XBARA1 → QuadTimer one-shots → pins: the pulse edges are hardware-timed.
  // (Routing constants from imxrt.h: XBARA1_IN_ENC1_POS_MATCH / XBARA1_IN_ENC2_POS_MATCH to the
  // QuadTimer inputs of PIN_CAM / PIN_LED; the timers count CAM_PULSE_US / pulseUs at 150 MHz.)
  encLed.enableInterrupts(nullptr);  // library hook: compare ISR → onLedMatch, index ISR → onIndex
  attachInterrupt(digitalPinToInterrupt(2), onIndex, RISING);
}

void loop() {
  while (Serial.available()) {
    int c = Serial.read();
    if (c == '\n') onLine();
    else if (nLine < (int)sizeof(line) - 1) line[nLine++] = (char)c;
    else { nLine = 0; sendLine("ERR E03 bad argument line too long"); }
  }
  while (evTail != evHead) {
    sendLine(evRing[evTail]);
    evTail = (evTail + 1) % 32;
  }
}
