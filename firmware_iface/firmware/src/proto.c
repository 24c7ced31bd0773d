/* robotd MCU protocol v1 — C codec. See proto.h and PROTOCOL.md. */
#include "proto.h"

#include <math.h>
#include <string.h>

#ifdef __AVR__
#include <util/crc16.h> /* avr-libc's optimised CCITT step (same polynomial, MSB first) */
#endif

uint16_t proto_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
#ifdef __AVR__
        crc = _crc_xmodem_update(crc, data[i]);
#else
        crc ^= (uint16_t)data[i] << 8;
        for (uint8_t b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
#endif
    }
    return crc;
}

int proto_body_size(uint8_t type)
{
    switch (type) {
    case PROTO_IDENTITY_REQUEST: return 4;
    case PROTO_WHEEL_SPEEDS: return 16;
    case PROTO_HEARTBEAT: return 4;
    case PROTO_KICK: return 2;
    case PROTO_CATCHER: return 2;
    case PROTO_SET_CONFIG: return 10;
    case PROTO_IDENTITY: return 16;
    case PROTO_ODOMETRY: return 20;
    case PROTO_IMU_RAW: return 18;
    case PROTO_BUTTONS: return 7;
    case PROTO_BALL: return 7;
    case PROTO_STATUS: return 16;
    case PROTO_HEARTBEAT_ACK: return 8;
    case PROTO_CONFIG_ACK: return 10;
    default: return -1;
    }
}

/* --- little-endian field access ------------------------------------------------ */

typedef struct { uint8_t *p; } wr_t;
typedef struct { const uint8_t *p; } rd_t;

static void put8(wr_t *w, uint8_t v) { *w->p++ = v; }
static void put16(wr_t *w, uint16_t v) { put8(w, (uint8_t)v); put8(w, (uint8_t)(v >> 8)); }
static void put32(wr_t *w, uint32_t v) { put16(w, (uint16_t)v); put16(w, (uint16_t)(v >> 16)); }
static void putf(wr_t *w, float f)
{
    uint32_t v; /* IEEE-754 binary32 on both gcc targets; memcpy avoids aliasing UB */
    memcpy(&v, &f, sizeof v);
    put32(w, v);
}
static uint8_t get8(rd_t *r) { return *r->p++; }
static uint16_t get16(rd_t *r) { uint16_t lo = get8(r); return (uint16_t)(lo | ((uint16_t)get8(r) << 8)); }
static uint32_t get32(rd_t *r) { uint32_t lo = get16(r); return lo | ((uint32_t)get16(r) << 16); }
static float getf(rd_t *r)
{
    uint32_t v = get32(r);
    float f;
    memcpy(&f, &v, sizeof f);
    return f;
}

static void put_config(wr_t *w, const proto_config_t *c)
{
    put16(w, c->watchdog_timeout_ms);
    put16(w, c->link_timeout_ms);
    put16(w, c->odometry_period_ms);
    put16(w, c->imu_period_ms);
    put16(w, c->status_period_ms);
}

static void get_config(rd_t *r, proto_config_t *c)
{
    c->watchdog_timeout_ms = get16(r);
    c->link_timeout_ms = get16(r);
    c->odometry_period_ms = get16(r);
    c->imu_period_ms = get16(r);
    c->status_period_ms = get16(r);
}

static void put_body(wr_t *w, const proto_msg_t *m)
{
    uint8_t i;
    switch (m->type) {
    case PROTO_IDENTITY_REQUEST: put32(w, m->u.identity_request.nonce); break;
    case PROTO_WHEEL_SPEEDS:
        for (i = 0; i < 4; i++) putf(w, m->u.wheel_speeds.wheel_rad_s[i]);
        break;
    case PROTO_HEARTBEAT: put32(w, m->u.heartbeat.token); break;
    case PROTO_KICK: put16(w, m->u.kick.pulse_ms); break;
    case PROTO_CATCHER: put16(w, (uint16_t)m->u.catcher.duty_permille); break;
    case PROTO_SET_CONFIG:
    case PROTO_CONFIG_ACK: put_config(w, &m->u.config); break;
    case PROTO_IDENTITY:
        put32(w, m->u.identity.nonce);
        put8(w, m->u.identity.fw_major);
        put8(w, m->u.identity.fw_minor);
        put8(w, m->u.identity.fw_patch);
        put8(w, m->u.identity.board);
        put32(w, m->u.identity.ticks_per_rev);
        put16(w, m->u.identity.watchdog_timeout_ms);
        put8(w, m->u.identity.capabilities);
        put8(w, m->u.identity.reset_cause);
        break;
    case PROTO_ODOMETRY:
        put32(w, m->u.odometry.mcu_time_us);
        for (i = 0; i < 4; i++) put32(w, (uint32_t)m->u.odometry.ticks[i]);
        break;
    case PROTO_IMU_RAW:
        put32(w, m->u.imu_raw.mcu_time_us);
        for (i = 0; i < 3; i++) put16(w, (uint16_t)m->u.imu_raw.accel[i]);
        for (i = 0; i < 3; i++) put16(w, (uint16_t)m->u.imu_raw.gyro[i]);
        put16(w, (uint16_t)m->u.imu_raw.temp);
        break;
    case PROTO_BUTTONS:
        put32(w, m->u.buttons.mcu_time_us);
        put8(w, m->u.buttons.state);
        put16(w, m->u.buttons.heading_presses);
        break;
    case PROTO_BALL:
        put32(w, m->u.ball.mcu_time_us);
        put8(w, m->u.ball.present);
        put16(w, m->u.ball.raw);
        break;
    case PROTO_STATUS:
        put32(w, m->u.status.mcu_time_us);
        put16(w, m->u.status.battery_mv);
        put16(w, m->u.status.faults);
        put8(w, m->u.status.flags);
        put8(w, m->u.status.kicks);
        put16(w, m->u.status.watchdog_trips);
        put16(w, m->u.status.rx_errors);
        put16(w, m->u.status.cmd_age_ms);
        break;
    case PROTO_HEARTBEAT_ACK:
        put32(w, m->u.heartbeat_ack.token);
        put32(w, m->u.heartbeat_ack.mcu_time_us);
        break;
    default: break;
    }
}

/* Returns PROTO_OK or PROTO_ERR_FIELD (same range checks as the Python codec). */
static proto_err_t get_body(rd_t *r, proto_msg_t *m)
{
    uint8_t i;
    switch (m->type) {
    case PROTO_IDENTITY_REQUEST: m->u.identity_request.nonce = get32(r); break;
    case PROTO_WHEEL_SPEEDS:
        for (i = 0; i < 4; i++) {
            m->u.wheel_speeds.wheel_rad_s[i] = getf(r);
            if (!isfinite(m->u.wheel_speeds.wheel_rad_s[i])) return PROTO_ERR_FIELD;
        }
        break;
    case PROTO_HEARTBEAT: m->u.heartbeat.token = get32(r); break;
    case PROTO_KICK:
        m->u.kick.pulse_ms = get16(r);
        if (m->u.kick.pulse_ms < 1 || m->u.kick.pulse_ms > PROTO_KICK_PULSE_MAX_MS)
            return PROTO_ERR_FIELD;
        break;
    case PROTO_CATCHER:
        m->u.catcher.duty_permille = (int16_t)get16(r);
        if (m->u.catcher.duty_permille < -1000 || m->u.catcher.duty_permille > 1000)
            return PROTO_ERR_FIELD;
        break;
    case PROTO_SET_CONFIG:
    case PROTO_CONFIG_ACK: get_config(r, &m->u.config); break;
    case PROTO_IDENTITY:
        m->u.identity.nonce = get32(r);
        m->u.identity.fw_major = get8(r);
        m->u.identity.fw_minor = get8(r);
        m->u.identity.fw_patch = get8(r);
        m->u.identity.board = get8(r);
        m->u.identity.ticks_per_rev = get32(r);
        m->u.identity.watchdog_timeout_ms = get16(r);
        m->u.identity.capabilities = get8(r);
        m->u.identity.reset_cause = get8(r);
        break;
    case PROTO_ODOMETRY:
        m->u.odometry.mcu_time_us = get32(r);
        for (i = 0; i < 4; i++) m->u.odometry.ticks[i] = (int32_t)get32(r);
        break;
    case PROTO_IMU_RAW:
        m->u.imu_raw.mcu_time_us = get32(r);
        for (i = 0; i < 3; i++) m->u.imu_raw.accel[i] = (int16_t)get16(r);
        for (i = 0; i < 3; i++) m->u.imu_raw.gyro[i] = (int16_t)get16(r);
        m->u.imu_raw.temp = (int16_t)get16(r);
        break;
    case PROTO_BUTTONS:
        m->u.buttons.mcu_time_us = get32(r);
        m->u.buttons.state = get8(r);
        m->u.buttons.heading_presses = get16(r);
        break;
    case PROTO_BALL:
        m->u.ball.mcu_time_us = get32(r);
        m->u.ball.present = get8(r);
        m->u.ball.raw = get16(r);
        break;
    case PROTO_STATUS:
        m->u.status.mcu_time_us = get32(r);
        m->u.status.battery_mv = get16(r);
        m->u.status.faults = get16(r);
        m->u.status.flags = get8(r);
        m->u.status.kicks = get8(r);
        m->u.status.watchdog_trips = get16(r);
        m->u.status.rx_errors = get16(r);
        m->u.status.cmd_age_ms = get16(r);
        break;
    case PROTO_HEARTBEAT_ACK:
        m->u.heartbeat_ack.token = get32(r);
        m->u.heartbeat_ack.mcu_time_us = get32(r);
        break;
    default: return PROTO_ERR_TYPE;
    }
    return PROTO_OK;
}

/* --- COBS (Cheshire & Baker), the same rules as the Python `cobs` package ------------ */

static size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

static proto_err_t cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *len)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0) return PROTO_ERR_COBS;
        uint8_t run = (uint8_t)(code - 1);
        if (i + run > n) return PROTO_ERR_COBS;
        if (o + run + 1 > cap) return PROTO_ERR_LENGTH;
        memcpy(out + o, in + i, run);
        i += run;
        o += run;
        if (code < 0xFF && i < n) out[o++] = 0;
    }
    *len = o;
    return PROTO_OK;
}

/* --- frames ------------------------------------------------------------------------ */

size_t proto_encode(const proto_msg_t *msg, uint8_t *out, size_t cap)
{
    uint8_t raw[PROTO_MAX_FRAME_BYTES];
    int body = proto_body_size(msg->type);
    if (body < 0 || cap < PROTO_MAX_ENCODED_BYTES) return 0;
    wr_t w = {raw};
    put8(&w, msg->version);
    put8(&w, msg->type);
    put16(&w, msg->seq);
    put_body(&w, msg);
    uint16_t crc = proto_crc16(raw, (size_t)(w.p - raw));
    put16(&w, crc);
    size_t n = cobs_encode(raw, (size_t)(w.p - raw), out);
    out[n++] = 0x00;
    return n;
}

proto_err_t proto_decode(const uint8_t *frame, size_t n, proto_msg_t *out, uint8_t flags)
{
    /* One spare byte so an over-long frame is caught as LENGTH, like Python's check. */
    uint8_t raw[PROTO_MAX_FRAME_BYTES + 2];
    size_t len = 0;
    proto_err_t err;
    if (n > PROTO_MAX_ENCODED_BYTES) return PROTO_ERR_TOO_LONG;
    err = cobs_decode(frame, n, raw, sizeof raw, &len);
    if (err != PROTO_OK) return err;
    if (len < PROTO_HEADER_BYTES + PROTO_CRC_BYTES || len > PROTO_MAX_FRAME_BYTES)
        return PROTO_ERR_LENGTH;
    uint16_t got = (uint16_t)(raw[len - 2] | (raw[len - 1] << 8));
    if (got != proto_crc16(raw, len - PROTO_CRC_BYTES)) return PROTO_ERR_CRC;
    rd_t r = {raw};
    out->version = get8(&r);
    out->type = get8(&r);
    out->seq = get16(&r);
    int idreq_any = (flags & PROTO_F_ANY_VERSION_IDREQ) && out->type == PROTO_IDENTITY_REQUEST;
    if (out->version != PROTO_VERSION && !idreq_any) return PROTO_ERR_VERSION;
    int body = proto_body_size(out->type);
    if (body < 0) return PROTO_ERR_TYPE;
    if ((size_t)body != len - PROTO_HEADER_BYTES - PROTO_CRC_BYTES) return PROTO_ERR_LENGTH;
    return get_body(&r, out);
}

void proto_rx_init(proto_rx_t *rx)
{
    rx->len = 0;
    rx->discarding = 0;
}

int proto_rx_byte(proto_rx_t *rx, uint8_t byte, proto_msg_t *out, uint8_t flags)
{
    if (byte == 0x00) {
        uint8_t len = rx->len, discarding = rx->discarding;
        rx->len = 0;
        rx->discarding = 0;
        if (discarding || len == 0) return 0; /* end of dropped run, or idle fill */
        proto_err_t err = proto_decode(rx->buf, len, out, flags);
        return err == PROTO_OK ? 1 : -(int)err;
    }
    if (rx->discarding) return 0;
    if (rx->len >= PROTO_MAX_ENCODED_BYTES) {
        rx->len = 0;
        rx->discarding = 1; /* no valid frame is this long: drop up to the next 0x00 */
        return -(int)PROTO_ERR_TOO_LONG;
    }
    rx->buf[rx->len++] = byte;
    return 0;
}
