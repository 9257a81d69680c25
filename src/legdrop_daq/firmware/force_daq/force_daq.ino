/*
 * legdrop force channel: Arduino Uno (ATmega328P, 16 MHz).
 *
 * Samples the force amplifier on A0 at 1 kHz and sends every sample to the
 * host as a frame of DESIGN.md section 5 (force_protocol.h) at 250000 baud.
 *
 * - Timer 1 in CTC mode interrupts every 1000 us exactly (16 MHz / 64 / 250);
 *   its interrupt takes micros() and starts the ADC conversion. Sample times
 *   never depend on loop().
 * - The ADC-complete interrupt puts (seq, micros, counts) into a ring buffer.
 *   Every sample taken gets the next seq, so one dropped because the ring is
 *   full (counted as an overrun) leaves a gap in seq that the host sees.
 * - loop() sends the samples in the ring as frames, and once a second a
 *   status frame with the overrun count (seq = last sample sent, t_us = when
 *   sent).
 *
 * ADC: AVcc reference (5 V on the Uno), prescaler 128 (125 kHz ADC clock,
 * 104 us per conversion). Build with `make firmware` (see docs/force-channel.md), or
 * open this folder in the Arduino IDE.
 */
#include "force_protocol.h"

#if F_CPU != 16000000L
#error "force_daq expects the Uno's 16 MHz clock (timer 1 top and 250000 baud)"
#endif

/* Timer 1 with prescaler 64 counts 250 ticks per millisecond. */
#define TIMER1_TOP ((F_CPU / 64UL) / (1000000UL / LEGDROP_SAMPLE_PERIOD_US) - 1)

struct Sample {
    uint16_t seq;
    uint16_t value;
    uint32_t t_us;
};

static volatile Sample ring[LEGDROP_RING_SIZE];
static volatile uint8_t ring_head; /* next slot the ADC interrupt writes */
static volatile uint8_t ring_tail; /* next slot loop() sends */
static volatile uint16_t next_seq;
static volatile uint16_t overruns; /* samples dropped with the ring full (saturates) */
static volatile uint32_t conversion_t_us;

static uint16_t last_seq_sent = 0xFFFF;
static uint32_t last_status_us;

ISR(TIMER1_COMPA_vect)
{
    conversion_t_us = micros();
    ADCSRA |= _BV(ADSC);
}

ISR(ADC_vect)
{
    uint16_t value = ADC;
    uint16_t seq = next_seq++;
    uint8_t head = ring_head;
    uint8_t next = (head + 1) & (LEGDROP_RING_SIZE - 1);
    if (next == ring_tail) {
        if (overruns != 0xFFFF) {
            overruns++;
        }
        return;
    }
    ring[head].seq = seq;
    ring[head].value = value;
    ring[head].t_us = conversion_t_us;
    ring_head = next;
}

static void send_frame(uint8_t type, uint16_t seq, uint32_t t_us, uint16_t value)
{
    uint8_t frame[LEGDROP_FRAME_SIZE];
    legdrop_encode_frame(frame, type, seq, t_us, value);
    Serial.write(frame, LEGDROP_FRAME_SIZE);
}

void setup()
{
    Serial.begin(LEGDROP_BAUD);

    ADMUX = _BV(REFS0);                                     /* AVcc reference, channel ADC0 */
    DIDR0 = _BV(ADC0D);                                     /* no digital input buffer on A0 */
    ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0); /* /128 */

    noInterrupts();
    TCCR1A = 0;
    TCCR1B = _BV(WGM12) | _BV(CS11) | _BV(CS10); /* CTC on OCR1A, clock / 64 */
    OCR1A = TIMER1_TOP;
    TCNT1 = 0;
    TIFR1 = _BV(OCF1A);
    TIMSK1 = _BV(OCIE1A);
    interrupts();
    last_status_us = micros();
}

void loop()
{
    uint8_t tail = ring_tail;
    if (tail != ring_head) {
        /* The interrupt never writes the tail slot while it is unsent. */
        uint16_t seq = ring[tail].seq;
        uint16_t value = ring[tail].value;
        uint32_t t_us = ring[tail].t_us;
        ring_tail = (tail + 1) & (LEGDROP_RING_SIZE - 1);
        send_frame(LEGDROP_TYPE_SAMPLE, seq, t_us, value);
        last_seq_sent = seq;
    }
    if (micros() - last_status_us >= LEGDROP_STATUS_PERIOD_US) {
        last_status_us += LEGDROP_STATUS_PERIOD_US;
        noInterrupts();
        uint16_t count = overruns;
        interrupts();
        send_frame(LEGDROP_TYPE_STATUS, last_seq_sent, micros(), count);
    }
}
