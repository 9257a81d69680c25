/*
 * force_sim: runs the force firmware (an ELF built for the Uno) in simavr
 * as an ATmega328P at 16 MHz, drives ADC0 with a waveform and hands the
 * bytes the firmware sends on its UART to the host side.
 *
 *   force_sim --elf build/force_daq.elf [--seconds S] [--wave SPEC]
 *             [--out-fd FD] [--realtime]
 *
 * --seconds S   simulated seconds to run (default 2; 0 = until killed)
 * --wave SPEC   the voltage on A0, in millivolts, as a function of the
 *               simulated time t in seconds:
 *                 const:MV
 *                 sine:OFFSET_MV:AMPLITUDE_MV:FREQ_HZ
 *                 ramp:LOW_MV:HIGH_MV:PERIOD_S   (sawtooth)
 *                 stdin                          (see below)
 *               default sine:2500:2000:2
 * --out-fd FD   where the UART bytes go (default 1, stdout); a pipe or the
 *               master side of a pseudo-terminal
 * --realtime    keep simulated time no ahead of the wall clock, so that a
 *               host program sees the device's real rate
 *
 * --wave stdin reads lines "t_s mv" (increasing t_s) from standard input
 * and holds each value until the next line's time, so that another program
 * (a simulator) can drive the input.
 *
 * The AVR's ADC gives floor(1024 * V / Vref) (ATmega328P datasheet); simavr
 * scales by 1023 / Vref instead. At each conversion start the harness
 * computes the datasheet's count of the waveform's voltage and feeds simavr
 * the voltage that makes it return exactly that count.
 *
 * Exit status 0 after the simulated time, 1 on a bad argument or firmware,
 * 2 if the simulated CPU crashed.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_time.h"

#define F_CPU_HZ 16000000UL
#define AVCC_MV 5000

enum wave_kind { WAVE_CONST, WAVE_SINE, WAVE_RAMP, WAVE_STDIN };

struct wave {
    enum wave_kind kind;
    double a, b, c;
    /* stdin: the current and the next point */
    double t0, v0, t1, v1;
    int eof;
};

static struct {
    avr_t *avr;
    struct wave wave;
    int out_fd;
    unsigned char out[4096];
    size_t out_len;
} sim;

static void flush_out(void)
{
    size_t done = 0;
    while (done < sim.out_len) {
        ssize_t n = write(sim.out_fd, sim.out + done, sim.out_len - done);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            if (errno == EAGAIN) {
                usleep(1000);
                continue;
            }
            perror("force_sim: write");
            exit(1);
        }
        done += (size_t)n;
    }
    sim.out_len = 0;
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    sim.out[sim.out_len++] = (unsigned char)value;
    if (sim.out_len == sizeof sim.out) {
        flush_out();
    }
}

static void stdin_advance(struct wave *w, double t)
{
    while (!w->eof && t >= w->t1) {
        w->t0 = w->t1;
        w->v0 = w->v1;
        if (scanf("%lf %lf", &w->t1, &w->v1) != 2) {
            w->eof = 1;
        }
    }
}

static double wave_mv(struct wave *w, double t)
{
    switch (w->kind) {
    case WAVE_CONST:
        return w->a;
    case WAVE_SINE:
        return w->a + w->b * sin(2.0 * M_PI * w->c * t);
    case WAVE_RAMP: {
        double phase = fmod(t, w->c) / w->c;
        return w->a + (w->b - w->a) * phase;
    }
    case WAVE_STDIN:
        stdin_advance(w, t);
        return w->v0;
    }
    return 0.0;
}

/* The datasheet's conversion result of mv against AVcc. */
static unsigned datasheet_counts(double mv)
{
    double counts = floor(1024.0 * mv / AVCC_MV);
    if (counts < 0) {
        return 0;
    }
    return counts > 1023 ? 1023 : (unsigned)counts;
}

static void adc_start(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    double t = (double)sim.avr->cycle / F_CPU_HZ;
    unsigned counts = datasheet_counts(wave_mv(&sim.wave, t));
    /* simavr returns (mv * 1023) / AVcc: the smallest mv that gives counts. */
    uint32_t mv = (uint32_t)((counts * (uint32_t)AVCC_MV + 1022) / 1023);
    avr_raise_irq(avr_io_getirq(sim.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0), mv);
}

static int parse_wave(const char *spec, struct wave *w)
{
    memset(w, 0, sizeof *w);
    if (sscanf(spec, "const:%lf", &w->a) == 1) {
        w->kind = WAVE_CONST;
        return 0;
    }
    if (sscanf(spec, "sine:%lf:%lf:%lf", &w->a, &w->b, &w->c) == 3) {
        w->kind = WAVE_SINE;
        return 0;
    }
    if (sscanf(spec, "ramp:%lf:%lf:%lf", &w->a, &w->b, &w->c) == 3 && w->c > 0) {
        w->kind = WAVE_RAMP;
        return 0;
    }
    if (strcmp(spec, "stdin") == 0) {
        w->kind = WAVE_STDIN;
        w->t1 = -1.0;
        stdin_advance(w, 0.0);
        return 0;
    }
    return -1;
}

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: force_sim --elf FIRMWARE.elf [--seconds S] [--wave SPEC] [--out-fd FD]"
            " [--realtime]\n");
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    const char *wave = "sine:2500:2000:2";
    double seconds = 2.0;
    int realtime = 0;
    sim.out_fd = 1;

    for (int i = 1; i < argc; i++) {
        int more = i + 1 < argc;
        if (!strcmp(argv[i], "--elf") && more) {
            elf = argv[++i];
        } else if (!strcmp(argv[i], "--seconds") && more) {
            seconds = atof(argv[++i]);
        } else if (!strcmp(argv[i], "--wave") && more) {
            wave = argv[++i];
        } else if (!strcmp(argv[i], "--out-fd") && more) {
            sim.out_fd = atoi(argv[++i]);
        } else if (!strcmp(argv[i], "--realtime")) {
            realtime = 1;
        } else {
            usage();
            return 1;
        }
    }
    if (!elf || seconds < 0) {
        usage();
        return 1;
    }
    if (parse_wave(wave, &sim.wave)) {
        fprintf(stderr, "force_sim: bad --wave %s\n", wave);
        return 1;
    }

    /* simavr prints its messages on stdout: keep them off the byte stream. */
    if (sim.out_fd == 1) {
        sim.out_fd = dup(1);
        dup2(2, 1);
    }

    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(elf, &firmware)) {
        fprintf(stderr, "force_sim: cannot read firmware %s\n", elf);
        return 1;
    }
    sim.avr = avr_make_mcu_by_name("atmega328p");
    if (!sim.avr) {
        fprintf(stderr, "force_sim: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(sim.avr);
    firmware.frequency = F_CPU_HZ;
    avr_load_firmware(sim.avr, &firmware);
    sim.avr->frequency = F_CPU_HZ;
    sim.avr->vcc = AVCC_MV;
    sim.avr->avcc = AVCC_MV;
    sim.avr->log = LOG_ERROR;

    /* Bytes go to out_fd only, not to simavr's console echo. */
    uint32_t flags = 0;
    avr_ioctl(sim.avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(sim.avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(sim.avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(sim.avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                            adc_start, NULL);

    avr_cycle_count_t end = (avr_cycle_count_t)(seconds * F_CPU_HZ);
    avr_cycle_count_t slice = F_CPU_HZ / 1000; /* flush and pace every simulated ms */
    avr_cycle_count_t next = slice;
    double start = wall_s();
    for (;;) {
        int state = avr_run(sim.avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            flush_out();
            fprintf(stderr, "force_sim: the simulated CPU %s at cycle %llu\n",
                    state == cpu_Crashed ? "crashed" : "stopped",
                    (unsigned long long)sim.avr->cycle);
            return 2;
        }
        if (sim.avr->cycle >= next) {
            next += slice;
            flush_out();
            if (realtime) {
                double ahead = (double)sim.avr->cycle / F_CPU_HZ - (wall_s() - start);
                if (ahead > 0.0005) {
                    usleep((useconds_t)(ahead * 1e6));
                }
            }
            if (end && sim.avr->cycle >= end) {
                break;
            }
        }
    }
    flush_out();
    return 0;
}
