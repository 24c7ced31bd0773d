/*
 * robotd MCU protocol v1 — the C codec (PROTOCOL.md beside firmware/ is the spec).
 *
 * Portable C99: the same file builds for the ATmega2560 (avr-gcc) and for the host test
 * (gcc, test/test_codec.c against ../vectors/protocol_v1.json). No malloc, no stdio.
 * Wire frame: COBS(header | body | crc16) 0x00; header = version u8, type u8, seq u16;
 * all fields little-endian; CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over
 * header + body.
 */
#ifndef ROBOTD_PROTO_H
#define ROBOTD_PROTO_H

#include <stddef.h>
#include <stdint.h>

#define PROTO_VERSION 1
#define PROTO_HEADER_BYTES 4
#define PROTO_CRC_BYTES 2
#define PROTO_MAX_BODY_BYTES 32
#define PROTO_MAX_FRAME_BYTES (PROTO_HEADER_BYTES + PROTO_MAX_BODY_BYTES + PROTO_CRC_BYTES)
/* COBS adds one code byte per 254 (here: one), plus the 0x00 delimiter. */
#define PROTO_MAX_ENCODED_BYTES (PROTO_MAX_FRAME_BYTES + PROTO_MAX_FRAME_BYTES / 254 + 2)
#define PROTO_KICK_PULSE_MAX_MS 50

enum proto_type {
    PROTO_IDENTITY_REQUEST = 0x01,
    PROTO_WHEEL_SPEEDS = 0x02,
    PROTO_HEARTBEAT = 0x03,
    PROTO_KICK = 0x04,
    PROTO_CATCHER = 0x05,
    PROTO_SET_CONFIG = 0x06,
    PROTO_IDENTITY = 0x81,
    PROTO_ODOMETRY = 0x82,
    PROTO_IMU_RAW = 0x83,
    PROTO_BUTTONS = 0x84,
    PROTO_BALL = 0x85,
    PROTO_STATUS = 0x86,
    PROTO_HEARTBEAT_ACK = 0x87,
    PROTO_CONFIG_ACK = 0x88,
};

/* Decode results; the names match the "kind" of the shared malformed vectors. */
typedef enum proto_err {
    PROTO_OK = 0,
    PROTO_ERR_COBS = 1,     /* "cobs"     */
    PROTO_ERR_TOO_LONG = 2, /* "too_long" */
    PROTO_ERR_LENGTH = 3,   /* "length"   */
    PROTO_ERR_CRC = 4,      /* "crc"      */
    PROTO_ERR_VERSION = 5,  /* "version"  */
    PROTO_ERR_TYPE = 6,     /* "type"     */
    PROTO_ERR_FIELD = 7,    /* "field"    */
    PROTO_ERR_BUFFER = 8,   /* encode: output buffer too small (a caller bug) */
} proto_err_t;

/* Status flags and faults (STATUS.flags, STATUS.faults). */
#define PROTO_FLAG_WATCHDOG_TRIPPED 0x01
#define PROTO_FLAG_MOTORS_ENABLED 0x02
#define PROTO_FLAG_KICKER_READY 0x04
#define PROTO_FLAG_CATCHER_ON 0x08
#define PROTO_FLAG_LINK_LOST 0x10
#define PROTO_FAULT_MOTOR0_STALL 0x0001 /* << wheel index */
#define PROTO_FAULT_BATTERY_LOW 0x0010
#define PROTO_FAULT_IMU_FAIL 0x0020
#define PROTO_FAULT_RX_OVERFLOW 0x0040

typedef struct {
    uint16_t watchdog_timeout_ms, link_timeout_ms, odometry_period_ms, imu_period_ms,
        status_period_ms;
} proto_config_t;

typedef struct {
    uint8_t version;
    uint8_t type;
    uint16_t seq;
    union {
        struct { uint32_t nonce; } identity_request;
        struct { float wheel_rad_s[4]; } wheel_speeds;
        struct { uint32_t token; } heartbeat;
        struct { uint16_t pulse_ms; } kick;
        struct { int16_t duty_permille; } catcher;
        proto_config_t config; /* SET_CONFIG and CONFIG_ACK */
        struct {
            uint32_t nonce;
            uint8_t fw_major, fw_minor, fw_patch, board;
            uint32_t ticks_per_rev;
            uint16_t watchdog_timeout_ms;
            uint8_t capabilities, reset_cause;
        } identity;
        struct { uint32_t mcu_time_us; int32_t ticks[4]; } odometry;
        struct { uint32_t mcu_time_us; int16_t accel[3], gyro[3], temp; } imu_raw;
        struct { uint32_t mcu_time_us; uint8_t state; uint16_t heading_presses; } buttons;
        struct { uint32_t mcu_time_us; uint8_t present; uint16_t raw; } ball;
        struct {
            uint32_t mcu_time_us;
            uint16_t battery_mv, faults;
            uint8_t flags, kicks;
            uint16_t watchdog_trips, rx_errors, cmd_age_ms;
        } status;
        struct { uint32_t token, mcu_time_us; } heartbeat_ack;
    } u;
} proto_msg_t;

/* Decode flag: accept IDENTITY_REQUEST of any version (an MCU must answer any host). */
#define PROTO_F_ANY_VERSION_IDREQ 0x01

/* CRC-16/CCITT-FALSE of n bytes. */
uint16_t proto_crc16(const uint8_t *data, size_t n);

/* Body size of a type, or -1 for an unknown type. */
int proto_body_size(uint8_t type);

/* Encode msg (its type, seq and version fields) into out: returns the frame length
 * including the trailing 0x00, or 0 when cap is too small or the type unknown. */
size_t proto_encode(const proto_msg_t *msg, uint8_t *out, size_t cap);

/* Decode one frame (the bytes between delimiters, without the 0x00). */
proto_err_t proto_decode(const uint8_t *frame, size_t n, proto_msg_t *out, uint8_t flags);

/* Streaming receiver: feed bytes one at a time. */
typedef struct {
    uint8_t buf[PROTO_MAX_ENCODED_BYTES];
    uint8_t len;
    uint8_t discarding;
} proto_rx_t;

void proto_rx_init(proto_rx_t *rx);
/* Returns 1 when *out holds a new message, 0 when more bytes are needed, or
 * -(proto_err_t) for a rejected frame (the receiver has already resynchronised). */
int proto_rx_byte(proto_rx_t *rx, uint8_t byte, proto_msg_t *out, uint8_t flags);

#endif
