/*
 * ATmega2560 (Arduino Mega 2560, 16 MHz) hardware layer: UART0, clock, ADC, pins.
 *
 * PINS (Arduino Mega names)
 *   UART0  D0/D1 (the USB-serial bridge)        kicker    PA4 (D26), high = solenoid on
 *   heading-offset button PC0 (D37) to GND, internal pull-up (pressed = low)
 *   ball sensor ADC0 (A0), IR break-beam: high = ball    battery ADC1 (A1) via 1:4 divider
 *   catcher PWM OC4B (D7) + direction PA5 (D27); motors: see motors_avr.c
 * Clock: Timer1 free-running at F_CPU/8 (0.5 µs), overflow counted in an ISR.
 * Tick: Timer0 CTC at 1 kHz only to wake the idle loop.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "hal.h"

#ifndef F_CPU
#error "F_CPU must be defined (the Makefile sets 16000000UL)"
#endif

#define BAUD 115200UL
#define RX_SIZE 128 /* powers of two: the index masks below rely on it */
#define TX_SIZE 256
#define ADC_REF_MV 5000UL
#define BATTERY_DIVIDER 4UL
#define BOARD_ATMEGA2560 1
#define BOARD_SIMAVR 3

static volatile uint8_t rx_buf[RX_SIZE], tx_buf[TX_SIZE];
static volatile uint8_t rx_head, rx_tail, rx_overflow;
static volatile uint8_t tx_head, tx_tail; /* uint8_t wraps at 256 == TX_SIZE */
static volatile uint32_t t1_overflows;
static uint8_t reset_cause;
static uint32_t kick_end_us;
static uint8_t kicking;

/* MCUSR survives the reset; the bootloader may clear it (then we say UNKNOWN). */
static void read_reset_cause(void)
{
    uint8_t r = MCUSR;
    MCUSR = 0;
    wdt_disable();
    reset_cause = (r & _BV(WDRF)) ? 4 : (r & _BV(BORF)) ? 3 : (r & _BV(EXTRF)) ? 2 : (r & _BV(PORF)) ? 1 : 0;
}

void hal_init(void)
{
    read_reset_cause();
    /* UART0: U2X for a 2.1 % error at 115200 instead of 3.5 %. */
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU / (8UL * BAUD)) - 1);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    /* Timer1: normal mode, /8. */
    TCCR1A = 0;
    TCCR1B = _BV(CS11);
    TIMSK1 = _BV(TOIE1);
    /* Timer0: CTC, /64, 250 counts = 1 ms. */
    TCCR0A = _BV(WGM01);
    TCCR0B = _BV(CS01) | _BV(CS00);
    OCR0A = 249;
    TIMSK0 = _BV(OCIE0A);
    /* ADC: AVCC reference, /128 = 125 kHz. */
    ADMUX = _BV(REFS0);
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    /* Pins. */
    DDRC &= (uint8_t)~_BV(PC0);
    PORTC |= _BV(PC0);
    DDRA |= _BV(PA4) | _BV(PA5);
    PORTA &= (uint8_t)~_BV(PA4);
    /* Catcher PWM: Timer4 fast PWM, TOP = ICR4 = 799 -> 20 kHz; OC4B. Shared with motor 3
     * (OC4A) in motors_avr.c, which sets the same mode. */
    DDRH |= _BV(PH4);
    TCCR4A = _BV(COM4A1) | _BV(COM4B1) | _BV(WGM41);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS40);
    ICR4 = 799;
    OCR4B = 0;
    motors_init();
    wdt_enable(WDTO_250MS); /* the firmware's own watchdog: a hung loop resets the MCU */
}

ISR(USART0_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (next == rx_tail) {
        rx_overflow = 1;
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

ISR(USART0_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail++;
}

ISR(TIMER1_OVF_vect) { t1_overflows++; }
ISR(TIMER0_COMPA_vect) { /* wake-up only */ }

uint32_t hal_micros(void)
{
    uint32_t ovf;
    uint16_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        t = TCNT1;
        ovf = t1_overflows;
        if ((TIFR1 & _BV(TOV1)) && t < 0x8000) ovf++; /* overflow pending, ISR not run yet */
    }
    return (ovf << 15) + (t >> 1); /* 65536 counts of 0.5 µs = 32768 µs per overflow */
}

int hal_uart_getc(void)
{
    int c = -1;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (rx_head != rx_tail) {
            c = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) & (RX_SIZE - 1));
        }
    }
    return c;
}

uint8_t hal_uart_take_overflow(void)
{
    uint8_t o;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        o = rx_overflow;
        rx_overflow = 0;
    }
    return o;
}

uint8_t hal_uart_write(const uint8_t *data, uint8_t n)
{
    uint8_t ok = 0;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        uint8_t used = (uint8_t)(tx_head - tx_tail);
        if ((uint16_t)used + n < TX_SIZE) {
            for (uint8_t i = 0; i < n; i++) tx_buf[tx_head++] = data[i];
            UCSR0B |= _BV(UDRIE0);
            ok = 1;
        }
    }
    return ok;
}

static uint16_t adc_read(uint8_t channel)
{
    ADMUX = (uint8_t)(_BV(REFS0) | (channel & 0x07));
    ADCSRB &= (uint8_t)~_BV(MUX5);
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC)) {
    } /* 104 µs; done at 100 Hz only */
    return ADC;
}

uint16_t hal_battery_mv(void)
{
    return (uint16_t)((uint32_t)adc_read(1) * ADC_REF_MV * BATTERY_DIVIDER / 1023UL);
}

uint16_t hal_ball_raw(void) { return adc_read(0); }
uint8_t hal_buttons(void) { return (PINC & _BV(PC0)) ? 0 : 1; }

void hal_kick(uint16_t pulse_ms)
{
    kick_end_us = hal_micros() + (uint32_t)pulse_ms * 1000UL;
    kicking = 1;
    PORTA |= _BV(PA4);
}

void hal_kick_update(uint32_t now_us)
{
    if (kicking && (int32_t)(now_us - kick_end_us) >= 0) {
        PORTA &= (uint8_t)~_BV(PA4);
        kicking = 0;
    }
}

void hal_catcher(int16_t duty_permille)
{
    int16_t d = duty_permille < 0 ? (int16_t)-duty_permille : duty_permille;
    if (duty_permille < 0) PORTA |= _BV(PA5);
    else PORTA &= (uint8_t)~_BV(PA5);
    OCR4B = (uint16_t)((uint32_t)d * 799UL / 1000UL);
}

uint8_t hal_board(void)
{
#ifdef ROBOTD_SIM_PLANT
    return BOARD_SIMAVR;
#else
    return BOARD_ATMEGA2560;
#endif
}

uint8_t hal_reset_cause(void) { return reset_cause; }

void hal_idle(void)
{
    wdt_reset();
    set_sleep_mode(SLEEP_MODE_IDLE);
    cli();
    if (rx_head == rx_tail) { /* no byte waiting: sleep until the next interrupt */
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}
