"""The MPU6050 register map as data (registers, bit fields, ranges), after the datasheet's names.

Source: InvenSense RM-MPU-6000A-00 rev 4.2 (register map) and PS-MPU-6000A-00 rev 3.4
(product specification). Bit positions are given as masks and shifts beside the register.
"""

from __future__ import annotations

from enum import IntEnum

# --- Identity ----------------------------------------------------------------------------
WHO_AM_I = 0x75
WHO_AM_I_MPU6050 = 0x68  # the genuine part (bits 6:1 of the I2C address, AD0 ignored)
# Clones and relatives answer these; they work with the same register map: warn, don't refuse.
WHO_AM_I_CLONES: dict[int, str] = {
    0x98: "a clone (often sold as MPU6050)",
    0x72: "an MPU6050 clone or MPU6052C",
    0x70: "an MPU6500-family part or clone",
}

# --- Configuration -----------------------------------------------------------------------
SMPLRT_DIV = 0x19  # sample rate = gyro output rate / (1 + SMPLRT_DIV)
CONFIG = 0x1A
CONFIG_DLPF_MASK = 0x07  # DLPF_CFG, bits 2:0
CONFIG_EXT_SYNC_MASK = 0x38  # EXT_SYNC_SET, bits 5:3 (we keep whatever is there: RMW)
GYRO_CONFIG = 0x1B
GYRO_CONFIG_FS_SHIFT = 3  # FS_SEL, bits 4:3
ACCEL_CONFIG = 0x1C
ACCEL_CONFIG_FS_SHIFT = 3  # AFS_SEL, bits 4:3
FIFO_EN = 0x23
FIFO_EN_TEMP = 0x80
FIFO_EN_XG = 0x40
FIFO_EN_YG = 0x20
FIFO_EN_ZG = 0x10
FIFO_EN_ACCEL = 0x08
# All four: each FIFO frame is then laid out exactly like the 14-byte burst from 0x3B.
FIFO_EN_ALL_14 = FIFO_EN_ACCEL | FIFO_EN_TEMP | FIFO_EN_XG | FIFO_EN_YG | FIFO_EN_ZG

# --- Interrupts --------------------------------------------------------------------------
INT_PIN_CFG = 0x37
INT_ENABLE = 0x38
INT_ENABLE_FIFO_OFLOW = 0x10
INT_ENABLE_DATA_RDY = 0x01
INT_STATUS = 0x3A  # cleared by reading it
INT_STATUS_FIFO_OFLOW = 0x10
INT_STATUS_DATA_RDY = 0x01

# --- Data: one 14-byte burst, big-endian int16 -------------------------------------------
ACCEL_XOUT_H = 0x3B  # accel x, y, z (0x3B-0x40), temp (0x41-0x42), gyro x, y, z (0x43-0x48)
BURST_LENGTH = 14
TEMP_LSB_PER_C = 340.0  # temperature in °C = counts / 340 + 36.53
TEMP_OFFSET_C = 36.53

# --- Power, reset, FIFO ------------------------------------------------------------------
SIGNAL_PATH_RESET = 0x68
SIGNAL_PATH_RESET_ALL = 0x07  # GYRO_RESET | ACCEL_RESET | TEMP_RESET
USER_CTRL = 0x6A
USER_CTRL_FIFO_EN = 0x40
USER_CTRL_FIFO_RESET = 0x04  # self-clearing
PWR_MGMT_1 = 0x6B
PWR_MGMT_1_DEVICE_RESET = 0x80  # self-clearing; registers return to reset values (asleep)
PWR_MGMT_1_SLEEP = 0x40
PWR_MGMT_1_CLKSEL_MASK = 0x07
PWR_MGMT_2 = 0x6C
FIFO_COUNTH = 0x72  # 16-bit count, read H and L in one transaction
FIFO_R_W = 0x74
FIFO_SIZE_BYTES = 1024
SMBUS_BLOCK_MAX = 32  # smbus2 / i2c-dev block transfer limit


class ClockSource(IntEnum):
    """PWR_MGMT_1 CLKSEL. The datasheet recommends a gyro PLL for stability."""

    INTERNAL_8MHZ = 0
    PLL_GYRO_X = 1
    PLL_GYRO_Y = 2
    PLL_GYRO_Z = 3
    STOP = 7


class GyroRange(IntEnum):
    """GYRO_CONFIG FS_SEL by full scale in °/s."""

    DPS_250 = 0
    DPS_500 = 1
    DPS_1000 = 2
    DPS_2000 = 3

    @classmethod
    def from_dps(cls, dps: int) -> GyroRange:
        """The FS_SEL for a full scale of ``dps`` (250, 500, 1000, 2000); ValueError else."""
        table = {250: cls.DPS_250, 500: cls.DPS_500, 1000: cls.DPS_1000, 2000: cls.DPS_2000}
        if dps not in table:
            raise ValueError(f"gyro full scale {dps} °/s: must be one of 250, 500, 1000, 2000")
        return table[dps]

    @property
    def lsb_per_dps(self) -> float:
        """Sensitivity, counts per °/s."""
        return (131.0, 65.5, 32.8, 16.4)[self.value]


class AccelRange(IntEnum):
    """ACCEL_CONFIG AFS_SEL by full scale in g."""

    G_2 = 0
    G_4 = 1
    G_8 = 2
    G_16 = 3

    @classmethod
    def from_g(cls, g: int) -> AccelRange:
        """The AFS_SEL for a full scale of ±``g`` (2, 4, 8, 16); ValueError else."""
        table = {2: cls.G_2, 4: cls.G_4, 8: cls.G_8, 16: cls.G_16}
        if g not in table:
            raise ValueError(f"accelerometer full scale {g} g: must be one of 2, 4, 8, 16")
        return table[g]

    @property
    def lsb_per_g(self) -> float:
        """Sensitivity, counts per g."""
        return (16384.0, 8192.0, 4096.0, 2048.0)[self.value]


# DLPF_CFG 0..6: gyro bandwidth (Hz) and delay (s); the gyro output rate is 8 kHz with
# DLPF_CFG 0 (and 7), 1 kHz otherwise.
DLPF_GYRO_BANDWIDTH_HZ = (256.0, 188.0, 98.0, 42.0, 20.0, 10.0, 5.0)
DLPF_GYRO_DELAY_S = (0.00098, 0.0019, 0.0028, 0.0048, 0.0083, 0.0134, 0.0186)


def gyro_output_rate_hz(dlpf_cfg: int) -> float:
    """The internal gyro rate that SMPLRT_DIV divides."""
    return 8000.0 if dlpf_cfg in (0, 7) else 1000.0


def decode_burst(data: bytes | list[int]) -> tuple[int, int, int, int, int, int, int]:
    """14 bytes from ACCEL_XOUT_H -> (ax, ay, az, temp, gx, gy, gz) signed counts."""
    out = []
    for i in range(0, BURST_LENGTH, 2):
        v = (data[i] << 8) | data[i + 1]
        out.append(v - 0x10000 if v & 0x8000 else v)
    return (out[0], out[1], out[2], out[3], out[4], out[5], out[6])
