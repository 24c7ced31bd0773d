/*
 * Motors and quadrature encoders on the ATmega2560 (real hardware build).
 *
 * PWM at 20 kHz (TOP 799): motor 0 OC3A (D5), 1 OC3B (D2), 2 OC3C (D3), 3 OC4A (D6);
 * direction PA0-PA3 (D22-D25), high = reverse. Encoders A/B on PK0..PK7 (A8-A15):
 * wheel i on PK(2i), PK(2i+1), decoded x4 in the PCINT2 interrupt.
 * Speed loop every 10 ms per wheel: duty = ff·ω_cmd + kp·e + ki·∫e, clamped to ±1
 * with conditional integration (no wind-up). Gains are starting values to tune on the
 * robot; a zero set-point switches the bridge off at once (no loop involved).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "hal.h"

#define TICKS_PER_REV 2048UL /* 512-line encoder counted on both edges of A and B */
#define PWM_TOP 799
#define LOOP_US 10000UL
#define MAX_RAD_S 60.0f
#define KFF (1.0f / MAX_RAD_S)
#define KP 0.02f
#define KI 0.2f
#define TWO_PI 6.2831853f

static volatile int32_t ticks[4];
static volatile uint8_t prev_pins;
static float target[4], integ[4];
static int32_t prev_ticks[4];
static uint32_t last_us;

/* Quadrature transition table: index (old AB << 2) | new AB -> -1, 0, +1. */
static const int8_t QDEC[16] = {0, 1, -1, 0, -1, 0, 0, 1, 1, 0, 0, -1, 0, -1, 1, 0};

ISR(PCINT2_vect)
{
    uint8_t pins = PINK, old = prev_pins;
    prev_pins = pins;
    for (uint8_t i = 0; i < 4; i++) {
        uint8_t o = (old >> (2 * i)) & 3, n = (pins >> (2 * i)) & 3;
        ticks[i] += QDEC[(o << 2) | n];
    }
}

static void pwm_write(uint8_t i, float duty)
{
    uint8_t rev = duty < 0;
    float d = rev ? -duty : duty;
    uint16_t ocr = (uint16_t)((d > 1.0f ? 1.0f : d) * PWM_TOP);
    if (rev) PORTA |= _BV(i);
    else PORTA &= (uint8_t)~_BV(i);
    switch (i) {
    case 0: OCR3A = ocr; break;
    case 1: OCR3B = ocr; break;
    case 2: OCR3C = ocr; break;
    default: OCR4A = ocr; break;
    }
}

void motors_init(void)
{
    DDRE |= _BV(PE3) | _BV(PE4) | _BV(PE5);
    DDRH |= _BV(PH3);
    DDRA |= 0x0F;
    TCCR3A = _BV(COM3A1) | _BV(COM3B1) | _BV(COM3C1) | _BV(WGM31);
    TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS30);
    ICR3 = PWM_TOP;
    TCCR4A |= _BV(COM4A1); /* Timer4 mode set in hal_init (shared with the catcher) */
    for (uint8_t i = 0; i < 4; i++) pwm_write(i, 0);
    DDRK = 0;
    PORTK = 0xFF; /* encoder outputs are open-collector on most gear motors */
    prev_pins = PINK;
    PCMSK2 = 0xFF;
    PCICR |= _BV(PCIE2);
    last_us = hal_micros();
}

void motors_set(const float rad_s[4])
{
    for (uint8_t i = 0; i < 4; i++) {
        target[i] = rad_s[i];
        if (rad_s[i] == 0.0f) {
            integ[i] = 0;
            pwm_write(i, 0); /* stop now, not at the next loop tick */
        }
    }
}

void motors_update(uint32_t now_us)
{
    if ((int32_t)(now_us - last_us) < (int32_t)LOOP_US) return;
    float dt = (float)(now_us - last_us) * 1e-6f;
    last_us = now_us;
    int32_t t[4];
    encoders_read(t);
    for (uint8_t i = 0; i < 4; i++) {
        float speed = (float)(t[i] - prev_ticks[i]) * TWO_PI / (float)TICKS_PER_REV / dt;
        prev_ticks[i] = t[i];
        if (target[i] == 0.0f) continue;
        float e = target[i] - speed;
        float u = KFF * target[i] + KP * e + KI * integ[i];
        if (u > -1.0f && u < 1.0f) integ[i] += e * dt; /* integrate only when not saturated */
        pwm_write(i, u);
    }
}

void encoders_read(int32_t out[4])
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        for (uint8_t i = 0; i < 4; i++) out[i] = ticks[i];
    }
}

uint32_t encoders_ticks_per_rev(void) { return TICKS_PER_REV; }
