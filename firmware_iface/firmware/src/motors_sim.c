/*
 * Motors and encoders for the simavr build (-DROBOTD_SIM_PLANT): a first-order plant,
 * dω/dt = (ω_cmd − ω)/τ with τ = 50 ms (as firmware_iface/mcu_model.py), integrated at
 * 1 kHz; encoder ticks are the integral of ω. The protocol logic above it is the real one.
 */
#include <math.h>

#include "hal.h"

#define TICKS_PER_REV 2048UL
#define TAU_S 0.05f
#define STEP_US 1000UL
#define TWO_PI 6.2831853f

static float target[4], omega[4], frac[4];
static int32_t ticks[4];
static uint32_t last_us;
static float decay; /* exp(-dt/τ) for one step */

void motors_init(void)
{
    decay = (float)exp(-(double)STEP_US * 1e-6 / TAU_S);
    last_us = hal_micros();
}

void motors_set(const float rad_s[4])
{
    for (uint8_t i = 0; i < 4; i++) target[i] = rad_s[i];
}

void motors_update(uint32_t now_us)
{
    const float k = (float)TICKS_PER_REV / TWO_PI * (float)STEP_US * 1e-6f;
    while ((int32_t)(now_us - last_us) >= (int32_t)STEP_US) {
        last_us += STEP_US;
        for (uint8_t i = 0; i < 4; i++) {
            omega[i] = target[i] + (omega[i] - target[i]) * decay;
            frac[i] += omega[i] * k;
            int32_t whole = (int32_t)floorf(frac[i]);
            ticks[i] += whole;
            frac[i] -= (float)whole;
        }
    }
}

void encoders_read(int32_t out[4])
{
    for (uint8_t i = 0; i < 4; i++) out[i] = ticks[i];
}

uint32_t encoders_ticks_per_rev(void) { return TICKS_PER_REV; }
