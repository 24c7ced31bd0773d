/*
 * simavr harness: runs the robotd firmware ELF on a simulated ATmega2560 at 16 MHz,
 * in real time, with UART0 bridged to a pty (simavr's uart_pty part).
 *
 *   simavr-harness FIRMWARE.elf
 *
 * Prints "PTY /dev/pts/N" on stdout once the pty exists (the host opens it at any baud:
 * a pty has none). Reads commands on stdin, one per line:
 *   button 0|1        heading-offset button released / pressed (PC0, active low)
 *   ball MV           ball-sensor voltage on ADC0, millivolts
 *   battery MV        battery voltage at the divider input, millivolts (ADC1 sees MV/4)
 *   quit
 * Exits on quit, EOF on stdin, SIGTERM/SIGINT, or when the firmware stops or crashes.
 *
 * Real time: simavr runs as fast as it can, so the loop sleeps whenever simulated time
 * (cycles / 16 MHz) is ahead of the wall clock; the firmware's watchdog timeout is then
 * 200 ms of wall time too. Slower than real time shows as "lag" on exit.
 */
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define F_CPU_HZ 16000000UL
#define VCC_MV 5000
#define BATTERY_DIVIDER 4
#define THROTTLE_EVERY 2000 /* avr_run calls between wall-clock checks */

static volatile sig_atomic_t stop;
static void on_signal(int sig) { (void)sig; stop = 1; }

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void set_adc(avr_t *avr, int channel, uint32_t mv)
{
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel), mv);
}

static void set_button(avr_t *avr, int pressed)
{
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), 0), pressed ? 0 : 1);
}

/* Non-blocking line reader on stdin; returns 0 to keep going, 1 to stop. */
static int poll_stdin(avr_t *avr)
{
    static char line[128];
    static size_t len;
    char c;
    ssize_t r;
    while ((r = read(STDIN_FILENO, &c, 1)) == 1) {
        if (c != '\n') {
            if (len + 1 < sizeof line) line[len++] = c;
            continue;
        }
        line[len] = 0;
        len = 0;
        unsigned v = 0;
        if (sscanf(line, "button %u", &v) == 1) set_button(avr, v != 0);
        else if (sscanf(line, "ball %u", &v) == 1) set_adc(avr, 0, v);
        else if (sscanf(line, "battery %u", &v) == 1) set_adc(avr, 1, v / BATTERY_DIVIDER);
        else if (strcmp(line, "quit") == 0) return 1;
        else fprintf(stderr, "harness: unknown command '%s'\n", line);
    }
    if (r == 0) return 1; /* EOF: our parent went away */
    return 0;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s FIRMWARE.elf\n", argv[0]);
        return 2;
    }
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0) {
        fprintf(stderr, "harness: cannot read ELF %s\n", argv[1]);
        return 1;
    }
    strcpy(fw.mmcu, "atmega2560");
    fw.frequency = F_CPU_HZ;
    fw.vcc = fw.avcc = fw.aref = VCC_MV;
    avr_t *avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega2560 core\n");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU_HZ;
    avr->vcc = avr->avcc = avr->aref = VCC_MV;

    uart_pty_t pty;
    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');

    set_button(avr, 0);
    set_adc(avr, 0, 500);                       /* no ball */
    set_adc(avr, 1, 16000 / BATTERY_DIVIDER);   /* a charged 4S pack */

    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    printf("PTY %s\n", pty.port[0].slavename);
    fflush(stdout);

    double t0 = now_s(), max_lag = 0;
    int state = cpu_Running;
    unsigned long calls = 0;
    while (!stop) {
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) break;
        if (++calls % THROTTLE_EVERY) continue;
        double sim = (double)avr->cycle / F_CPU_HZ, wall = now_s() - t0;
        if (sim > wall) {
            struct timespec ts = {0, (long)((sim - wall) * 1e9)};
            nanosleep(&ts, NULL);
        } else if (wall - sim > max_lag) {
            max_lag = wall - sim;
        }
        if (calls % (THROTTLE_EVERY * 16) == 0 && poll_stdin(avr)) break;
    }
    fprintf(stderr, "harness: %s after %.3f s simulated, max lag %.3f s\n",
            state == cpu_Crashed ? "firmware crashed" : "stopped",
            (double)avr->cycle / F_CPU_HZ, max_lag);
    fflush(stderr);
    /* No uart_pty_stop(): in simavr 1.6 it can wait forever on its reader thread; the
     * kernel closes the pty and frees everything at exit anyway. */
    _exit(state == cpu_Crashed ? 3 : 0);
}
