/*
 * wire.h - the shim's wire protocol (version 4): constants shared by every part of the
 * shim. protocol/shim_wire.py is the Python side of the same format and
 * tests/test_shim_wire.py checks that the numbers here equal the module's; docs/shim.md
 * documents both.
 */
#ifndef SONARHIL_WIRE_H
#define SONARHIL_WIRE_H

#define WIRE_MAGIC0 'S'
#define WIRE_MAGIC1 'H'
#define WIRE_VERSION 1      /* ops 0x01..0x04 go out as version 1, so a v1 server serves them */
#define WIRE_VERSION_LINE 3 /* LINE / RELEASE go out as version 3, on the process's held report connection
                              * (its reports end when it closes); older servers answer EPROTONOSUPPORT */
#define WIRE_VERSION_WRITE 4 /* WRITE goes out as version 4 on the held connection; an older server answers
                              * EPROTONOSUPPORT and the bytes go to the pty as the program wrote them */

#define OP_OPEN 0x01
#define OP_I2C 0x02
#define OP_SPI 0x03
#define OP_SET 0x04
#define OP_LINE 0x05
#define OP_RELEASE 0x06
#define OP_WRITE 0x07 /* version 4: bytes a program wrote on a served pty, stamped at the call */
#define OP_REPLY 0x80

#define KIND_I2C 1
#define KIND_SPI 2

#define REQ_HDR 12 /* 'S' 'H' u8 version, u8 op, u32 seq, u32 len */
#define REP_HDR 16 /* 'S' 'H' u8 version, u8 op|0x80, u32 seq, i32 status, u32 len */
#define MAX_REPLY 0x100000 /* 1 MiB */

#define I2C_WIRE_MSG_HDR 6  /* u16 addr, u16 flags, u16 len */
#define I2C_WIRE_READ 0x1   /* flags bit 0: a read message */
#define SPI_WIRE_HDR 8      /* u16 n, u16 0, u32 mode */
#define SPI_WIRE_XFER_HDR 16 /* u32 len, u32 speed_hz, u16 delay_us, u8 cs_change, u8 word_delay_us, u32 flags */
#define SPI_WIRE_TX 0x1     /* transfer flags: the program gave a tx buffer (or no buffer at all) */
#define SPI_WIRE_RX 0x2     /* the program gave an rx buffer */

#define WRITE_HDR 16        /* u32 pid, u16 path_len, u16 0, u64 t_ns (CLOCK_MONOTONIC at the call); path, data */
#define WRITE_MAX 65536     /* a longer write() sends this much and returns the count, as a short write */

#define LINE_CALL_TCSETATTR 1
#define LINE_CALL_TCSETS 2
#define LINE_CALL_TCSETS2 3
#define LINE_CALL_TCSETA 4

#endif
