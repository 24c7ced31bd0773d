/*
 * MPU6050 on the ATmega2560's TWI (SDA D20, SCL D21) at 400 kHz, address 0x68 (AD0 low).
 * Register use as in robotd/sensors/imu/mpu6050.py: reset via PWR_MGMT_1 0x80,
 * wake with CLKSEL=1; SMPLRT_DIV 4 -> 200 Hz with DLPF_CFG 3; ±500 °/s; one 14-byte
 * burst from 0x3B per sample (byte-wise reads tear samples). Every bus wait has a
 * bound, so a missing or hung chip costs at most ~1 ms and is reported as IMU_FAIL.
 */
#include <avr/io.h>
#include <util/delay.h>
#include <util/twi.h>

#include "hal.h"

#define MPU_ADDR 0x68
#define REG_SMPLRT_DIV 0x19
#define REG_CONFIG 0x1A
#define REG_GYRO_CONFIG 0x1B
#define REG_ACCEL_CONFIG 0x1C
#define REG_ACCEL_XOUT_H 0x3B
#define REG_PWR_MGMT_1 0x6B
#define REG_WHO_AM_I 0x75
#define TWI_SPIN_MAX 2000U /* ~1 ms of polling at 16 MHz */

static uint8_t twi_wait(void)
{
    for (uint16_t i = 0; i < TWI_SPIN_MAX; i++)
        if (TWCR & _BV(TWINT)) return 1;
    return 0;
}

static uint8_t twi_start(uint8_t addr_rw)
{
    TWCR = _BV(TWINT) | _BV(TWSTA) | _BV(TWEN);
    if (!twi_wait()) return 0;
    if (TW_STATUS != TW_START && TW_STATUS != TW_REP_START) return 0;
    TWDR = addr_rw;
    TWCR = _BV(TWINT) | _BV(TWEN);
    if (!twi_wait()) return 0;
    return TW_STATUS == TW_MT_SLA_ACK || TW_STATUS == TW_MR_SLA_ACK;
}

static void twi_stop(void) { TWCR = _BV(TWINT) | _BV(TWSTO) | _BV(TWEN); }

static uint8_t twi_write(uint8_t b)
{
    TWDR = b;
    TWCR = _BV(TWINT) | _BV(TWEN);
    return twi_wait() && TW_STATUS == TW_MT_DATA_ACK;
}

static uint8_t write_reg(uint8_t reg, uint8_t val)
{
    uint8_t ok = twi_start((MPU_ADDR << 1) | TW_WRITE) && twi_write(reg) && twi_write(val);
    twi_stop();
    return ok;
}

static uint8_t read_regs(uint8_t reg, uint8_t *out, uint8_t n)
{
    uint8_t ok = twi_start((MPU_ADDR << 1) | TW_WRITE) && twi_write(reg) &&
                 twi_start((MPU_ADDR << 1) | TW_READ);
    for (uint8_t i = 0; ok && i < n; i++) {
        TWCR = _BV(TWINT) | _BV(TWEN) | (i + 1 < n ? _BV(TWEA) : 0); /* NACK the last byte */
        ok = twi_wait();
        out[i] = TWDR;
    }
    twi_stop();
    return ok;
}

uint8_t imu_init(void)
{
    uint8_t who = 0;
    TWSR = 0;
    TWBR = (uint8_t)((F_CPU / 400000UL - 16) / 2);
    if (!read_regs(REG_WHO_AM_I, &who, 1)) return 0;
    /* 0x68 genuine; 0x98 / 0x72 / 0x70 are clones that work the same: accept them. */
    if (who != 0x68 && who != 0x98 && who != 0x72 && who != 0x70) return 0;
    if (!write_reg(REG_PWR_MGMT_1, 0x80)) return 0;
    _delay_ms(100);
    return write_reg(REG_PWR_MGMT_1, 0x01) && write_reg(REG_SMPLRT_DIV, 4) &&
           write_reg(REG_CONFIG, 3) && write_reg(REG_GYRO_CONFIG, 1 << 3) &&
           write_reg(REG_ACCEL_CONFIG, 3 << 3); /* +-16 g: the host's imu.accel_range_g */
}

uint8_t imu_read(int16_t accel[3], int16_t gyro[3], int16_t *temp)
{
    uint8_t b[14];
    if (!read_regs(REG_ACCEL_XOUT_H, b, sizeof b)) return 0;
    for (uint8_t i = 0; i < 3; i++) {
        accel[i] = (int16_t)((b[2 * i] << 8) | b[2 * i + 1]); /* the chip is big-endian */
        gyro[i] = (int16_t)((b[8 + 2 * i] << 8) | b[9 + 2 * i]);
    }
    *temp = (int16_t)((b[6] << 8) | b[7]);
    return 1;
}
