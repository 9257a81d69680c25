/*
 * The force serial protocol (Arduino -> host) of DESIGN.md section 5.
 *
 * The same figures are in legdrop_daq/force_protocol.py, which is the
 * protocol's reference; tests/test_force_protocol.py reads every LEGDROP_
 * #define of this file and fails if one differs from the Python module.
 *
 * One 12-byte frame per sample, little-endian, 250000 baud 8N1:
 *   0  2  sync 0xA5 0x5A
 *   2  1  type: 0x01 sample, 0x02 status
 *   3  2  seq, uint16: +1 per sample taken, wraps; status: seq of the last sample sent
 *   5  4  t_us, uint32: micros() at conversion start (status: when sent)
 *   9  2  value: sample = ADC counts 0..1023; status = overrun count
 *  11  1  CRC-8 (polynomial 0x07, init 0x00, no reflection) over bytes 2..10
 */
#ifndef LEGDROP_FORCE_PROTOCOL_H
#define LEGDROP_FORCE_PROTOCOL_H

#include <stdint.h>

#define LEGDROP_SYNC0 0xA5
#define LEGDROP_SYNC1 0x5A
#define LEGDROP_FRAME_SIZE 12
#define LEGDROP_TYPE_SAMPLE 0x01
#define LEGDROP_TYPE_STATUS 0x02
#define LEGDROP_CRC8_POLY 0x07
#define LEGDROP_CRC8_INIT 0x00
#define LEGDROP_BAUD 250000UL
#define LEGDROP_SAMPLE_PERIOD_US 1000UL
#define LEGDROP_STATUS_PERIOD_US 1000000UL
/* Slots of the ring buffer between the ADC interrupt and loop() (a power of two;
   one stays empty, so it holds 63 samples: 63 ms of output backlog). */
#define LEGDROP_RING_SIZE 64
#define LEGDROP_ADC_MAX 1023

/* CRC-8 as above, MSB first. */
static inline uint8_t legdrop_crc8(const uint8_t *data, uint8_t n)
{
    uint8_t crc = LEGDROP_CRC8_INIT;
    while (n--) {
        crc ^= *data++;
        for (uint8_t bit = 0; bit < 8; bit++) {
            crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ LEGDROP_CRC8_POLY) : (uint8_t)(crc << 1);
        }
    }
    return crc;
}

/* Lay out one frame in frame[0..11]. */
static inline void legdrop_encode_frame(uint8_t *frame, uint8_t type, uint16_t seq,
                                        uint32_t t_us, uint16_t value)
{
    frame[0] = LEGDROP_SYNC0;
    frame[1] = LEGDROP_SYNC1;
    frame[2] = type;
    frame[3] = (uint8_t)seq;
    frame[4] = (uint8_t)(seq >> 8);
    frame[5] = (uint8_t)t_us;
    frame[6] = (uint8_t)(t_us >> 8);
    frame[7] = (uint8_t)(t_us >> 16);
    frame[8] = (uint8_t)(t_us >> 24);
    frame[9] = (uint8_t)value;
    frame[10] = (uint8_t)(value >> 8);
    frame[11] = legdrop_crc8(frame + 2, 9);
}

#endif /* LEGDROP_FORCE_PROTOCOL_H */
