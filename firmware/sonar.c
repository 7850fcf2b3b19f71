/*
 * sonarhil reference firmware: the robot's AT89C51 at 11.0592 MHz (docs/firmware.md).
 *
 * The paper's sweep: on 'S' from the base station, for each of 12 positions 30 degrees
 * apart, step the turntable motor through its coil phases on P1.0..P1.3 (ULN2003 inputs,
 * half-step sequence, docs/devices/stepper.md STEP-SEQ-2), let it settle, command the SRF02
 * over the hardware UART (mode 3, TB8 = 1: 9600 8N2 on the wire, docs/devices/srf02.md
 * SRF02-SER-1, SRF02-SER-2), wait 70 ms (SRF02-TIMING-1), ask for the range and read its
 * two bytes. Then report the sweep to the TCP/IP stack device on the link: a bit-banged
 * 9600 8N1 output on P3.4; the device's own output (the base station's commands) shares
 * RXD with the SRF02's Tx, as the SRF02's Tx is high impedance between replies
 * (SRF02-SER-3).
 *
 * Report frame (protocol/robot_link.py): 'R', sweep number, 12 x (range high, range low)
 * in cm, in index order (position k at k * 30 degrees), the SRF02's auto-tune minimum
 * (high, low; SRF02-TUNE-2), then the sum of all previous bytes modulo 256.
 * At reset the firmware sends 'B' (booted). Odd sweeps run 11..0 so the cable never winds
 * a whole turn.
 *
 * Deliberate bugs for the conformance tests (make -C firmware variants):
 *   BUG_SHORT_WAIT   asks for the range 40 ms after the ranging command (< 65 ms)
 *   BUG_MODE1        UART mode 1: 8N1 frames (one stop bit) to a 9600 8N2 ranger
 *   BUG_STEP_RANGING steps to the next position while the SRF02 is ranging
 *   BUG_PHASE_ORDER  coils energised A, A', B, B' (a wiring-order mistake): 180-degree jumps
 */
#include <8051.h>

#define SRF02_ADDRESS 0x00
#define CMD_RANGE_CM 0x51
#define CMD_GET_RANGE 0x5E
#define CMD_GET_MINIMUM 0x5F
#define POSITIONS 12
#define HALF_STEPS_PER_POSITION 8 /* 96 half steps a turn: 30 degrees (STEP-MOTOR-1) */
#define STEP_MS 10                /* 100 half steps/s, under the pull-in rate (STEP-DEC-2) */
#define SETTLE_MS 30
#ifdef BUG_SHORT_WAIT
#define RANGE_WAIT_MS 40
#else
#define RANGE_WAIT_MS 70
#endif
#define REPLY_TIMEOUT_MS 20

/* P3.4 is written as a whole port byte from a shadow: one MOV a change (ucsim's VCD
 * dumper records byte writes to P3; docs/firmware.md). */
#define LINK_BIT 0x10
static unsigned char p3 = 0xFF;
#define LINK_TX(level) do { p3 = (level) ? (p3 | LINK_BIT) : (p3 & ~LINK_BIT); P3 = p3; } while (0)

#ifdef BUG_PHASE_ORDER
static __code unsigned char phases[8] = {0x01, 0x01, 0x04, 0x04, 0x02, 0x02, 0x08, 0x08};
#else
/* A, AB, B, BA', A', A'B', B', B'A: P1.0 = A, P1.1 = B, P1.2 = A', P1.3 = B' */
static __code unsigned char phases[8] = {0x01, 0x03, 0x02, 0x06, 0x04, 0x0C, 0x08, 0x09};
#endif

static unsigned char phase;
static unsigned char sweeps;
static unsigned int ranges[POSITIONS];

/* Timer 0 mode 1, 1 ms: 921.6 machine cycles at 11.0592 MHz, 922 counted. */
static void delay_ms(unsigned int ms)
{
    TMOD = (TMOD & 0xF0) | 0x01;
    while (ms--) {
        TR0 = 0;
        TH0 = 0xFC;
        TL0 = 0x66;
        TF0 = 0;
        TR0 = 1;
        while (!TF0)
            ;
    }
    TR0 = 0;
}

static void step(signed char dir)
{
    phase = (phase + dir) & 7;
    P1 = (P1 & 0xF0) | phases[phase];
    delay_ms(STEP_MS);
}

static void move_position(signed char dir)
{
    unsigned char i;
    for (i = 0; i < HALF_STEPS_PER_POSITION; i++)
        step(dir);
}

static void uart_send(unsigned char b)
{
    TI = 0;
    SBUF = b;
    while (!TI)
        ;
}

/* A byte from RXD within timeout_ms, or -1. */
static int uart_recv(unsigned int timeout_ms)
{
    TMOD = (TMOD & 0xF0) | 0x01;
    while (timeout_ms--) {
        TR0 = 0;
        TH0 = 0xFC;
        TL0 = 0x66;
        TF0 = 0;
        TR0 = 1;
        while (!TF0)
            if (RI) {
                RI = 0;
                TR0 = 0;
                return SBUF;
            }
    }
    TR0 = 0;
    return -1;
}

/* 9600 8N1 on P3.4: 96 machine cycles a bit, timed by Timer 0 in mode 2 (reload 0xA0). */
static void link_send(unsigned char b)
{
    unsigned char i;
    TMOD = (TMOD & 0xF0) | 0x02;
    TH0 = 0xA0;
    TL0 = 0xA0;
    TF0 = 0;
    TR0 = 1;
    LINK_TX(0);
    while (!TF0)
        ;
    TF0 = 0;
    for (i = 0; i < 8; i++) {
        LINK_TX(b & 1);
        b >>= 1;
        while (!TF0)
            ;
        TF0 = 0;
    }
    LINK_TX(1);
    while (!TF0)
        ;
    TF0 = 0;
    TR0 = 0;
}

/* Two reply bytes, high first, after a get command; 0 when the ranger does not answer. */
static unsigned int srf02_get(unsigned char command)
{
    int hi, lo;
    RI = 0;
    uart_send(SRF02_ADDRESS);
    uart_send(command);
    hi = uart_recv(REPLY_TIMEOUT_MS);
    lo = hi < 0 ? -1 : uart_recv(REPLY_TIMEOUT_MS);
    if (lo < 0)
        return 0;
    return ((unsigned int)hi << 8) | (unsigned int)lo;
}

static unsigned int srf02_range(signed char next_dir)
{
    (void)next_dir;
    uart_send(SRF02_ADDRESS);
    uart_send(CMD_RANGE_CM);
#ifdef BUG_STEP_RANGING
    if (next_dir)
        move_position(next_dir); /* the shaft turns while the SRF02 listens */
    delay_ms(RANGE_WAIT_MS > 80 ? RANGE_WAIT_MS - 80 : 0);
#else
    delay_ms(RANGE_WAIT_MS);
#endif
    return srf02_get(CMD_GET_RANGE);
}

static void sweep(void)
{
    unsigned char k, n, sum;
    unsigned int minimum;
    signed char dir = (sweeps & 1) ? -1 : 1;
    k = (sweeps & 1) ? POSITIONS - 1 : 0;
    for (n = 0; n < POSITIONS; n++) {
        signed char next = (n == POSITIONS - 1) ? 0 : dir;
        delay_ms(SETTLE_MS);
        ranges[k] = srf02_range(next);
#ifndef BUG_STEP_RANGING
        if (next)
            move_position(next);
#endif
        k += dir;
    }
    minimum = srf02_get(CMD_GET_MINIMUM); /* in cm: the last ranging was in cm */
    link_send('R');
    link_send(sweeps);
    sum = 'R' + sweeps;
    for (k = 0; k < POSITIONS; k++) {
        link_send(ranges[k] >> 8);
        link_send(ranges[k] & 0xFF);
        sum += (ranges[k] >> 8) + (ranges[k] & 0xFF);
    }
    link_send(minimum >> 8);
    link_send(minimum & 0xFF);
    sum += (minimum >> 8) + (minimum & 0xFF);
    link_send(sum);
    sweeps++;
}

void main(void)
{
    LINK_TX(1);
    phase = 0;
    P1 = (P1 & 0xF0) | phases[0]; /* energise: hold position 0 */
#ifdef BUG_MODE1
    SCON = 0x50; /* mode 1: 8N1 */
#else
    SCON = 0xD8; /* mode 3, REN, TB8 = 1: the ninth bit is a second stop bit */
#endif
    PCON &= 0x7F; /* SMOD = 0 */
    TMOD = 0x21;  /* Timer 1 mode 2 (baud), Timer 0 mode 1 */
    TH1 = 0xFD;   /* 11059200 / 12 / 32 / 3 = 9600 baud */
    TL1 = 0xFD;
    TR1 = 1;
    delay_ms(100); /* the SRF02 needs time after power-up */
    link_send('B');
#ifdef AUTO_SWEEP
    sweep(); /* real-time mode (docs/firmware.md): no base station on RXD, which is the pty's */
#endif
    for (;;) {
        int c = uart_recv(1000);
        if (c == 'S')
            sweep();
    }
}
