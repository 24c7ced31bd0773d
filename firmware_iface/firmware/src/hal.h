/*
 * The hardware the firmware logic (mcu.c) needs. Implemented for the ATmega2560 by
 * hal_avr.c (UART0, Timer1 clock, ADC, pins) plus motors_avr.c (PWM, encoders, speed
 * loop) or motors_sim.c (a first-order plant, for simavr), and imu_avr.c (MPU6050 on TWI).
 * Pin map: see PINS in hal_avr.c and firmware_iface/README.md.
 */
#ifndef ROBOTD_HAL_H
#define ROBOTD_HAL_H

#include <stdint.h>

void hal_init(void);

/* Microseconds since boot, wrapping at 2^32 (71.6 min). */
uint32_t hal_micros(void);

/* UART0 at 115200 8N1. getc: next received byte or -1. write: all n bytes or none
 * (returns 0 when the TX buffer lacks room, so a frame is never sent half). */
int hal_uart_getc(void);
uint8_t hal_uart_write(const uint8_t *data, uint8_t n);
uint8_t hal_uart_take_overflow(void); /* 1 if RX bytes were lost since the last call */

/* Wheels: set-points in rad/s (wheel i as in drive.alpha_deg); update runs the speed
 * loop (or the plant) and must be called at least every millisecond or so. */
void motors_init(void);
void motors_set(const float rad_s[4]);
void motors_update(uint32_t now_us);
void encoders_read(int32_t ticks[4]);
uint32_t encoders_ticks_per_rev(void);

uint16_t hal_battery_mv(void);
uint8_t hal_buttons(void);   /* bit 0: heading-offset button pressed (not debounced) */
uint16_t hal_ball_raw(void); /* ball sensor ADC, 0..1023 */
void hal_kick(uint16_t pulse_ms);
void hal_kick_update(uint32_t now_us);
void hal_catcher(int16_t duty_permille);

/* MPU6050: init returns 1 if the chip answered WHO_AM_I; read returns 1 on success. */
uint8_t imu_init(void);
uint8_t imu_read(int16_t accel[3], int16_t gyro[3], int16_t *temp);

uint8_t hal_board(void);        /* messages.Board */
uint8_t hal_reset_cause(void);  /* messages.ResetCause, from MCUSR at boot */
void hal_idle(void);            /* sleep until the next interrupt (1 kHz tick at least) */

#endif
