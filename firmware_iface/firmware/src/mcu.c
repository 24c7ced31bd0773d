/*
 * The firmware's protocol logic, mirroring firmware_iface/mcu_model.py (keep them in step):
 * - WHEEL_SPEEDS is the only proof of life for motion: no new one within
 *   watchdog_timeout_ms (default 200) -> motors to zero, WATCHDOG_TRIPPED, an immediate
 *   STATUS. The next WHEEL_SPEEDS clears the trip.
 * - No valid frame at all within link_timeout_ms -> LINK_LOST, catcher off.
 * - Telemetry: ODOMETRY, IMU_RAW, STATUS at the configured periods; BUTTONS and BALL on
 *   change and at 2 Hz / 5 Hz; STATUS also whenever flags or faults change.
 * Times are u32 microseconds; differences are taken as signed so wrapping is harmless.
 */
#include "mcu.h"

#include <string.h>

#include "hal.h"
#include "proto.h"

#define CAP_IMU 0x01
#define CAP_KICKER 0x02
#define CAP_CATCHER 0x04
#define CAP_BALL 0x08
#define CAP_BUTTONS 0x10
#define CAP_BATTERY 0x20

#define MAX_WHEEL_RAD_S 60.0f
#define KICKER_RECHARGE_US 1000000UL
#define STALL_DETECT_US 300000UL
#define STALL_MIN_CMD_RAD_S 1.0f
#define STALL_RATIO 0.1f
#define BATTERY_LOW_MV 13200
#define BUTTONS_PERIOD_US 500000UL
#define BALL_PERIOD_US 200000UL
#define BALL_THRESHOLD_RAW 512
#define DEBOUNCE_US 20000UL
#define INPUT_PERIOD_US 10000UL /* buttons, ball, battery sampled at 100 Hz */
#define TWO_PI 6.2831853f

static proto_rx_t rx;
static proto_config_t cfg;
static uint16_t tx_seq;
static uint8_t imu_ok;

static float cmd[4];
static uint8_t cmd_seen, rx_seen, tripped, link_lost;
static uint32_t last_cmd_us, last_rx_us, last_kick_us;
static uint16_t trips, rx_errors, faults;
static uint8_t kicks;
static int16_t catcher;

static uint32_t next_odo, next_imu, next_status, next_buttons, next_ball, next_input;
static uint8_t btn_stable, btn_raw_prev, last_btn_sent = 0xFF;
static uint32_t btn_changed_us;
static uint16_t presses, last_presses_sent, ball_raw, battery_mv;
static uint8_t last_ball_sent = 0xFF;
static uint8_t last_flags_sent = 0xFF;
static uint16_t last_faults_sent = 0xFFFF;

static int32_t stall_prev[4];
static uint32_t stall_prev_us, stall_since[4];
static uint8_t stall_timing[4];

static int32_t since(uint32_t now, uint32_t then) { return (int32_t)(now - then); }

static void send(proto_msg_t *m)
{
    uint8_t buf[PROTO_MAX_ENCODED_BYTES];
    m->version = PROTO_VERSION;
    m->seq = tx_seq++;
    size_t n = proto_encode(m, buf, sizeof buf);
    if (n) hal_uart_write(buf, (uint8_t)n); /* dropped whole when TX is full */
}

static uint8_t flags_now(uint32_t now)
{
    uint8_t f = 0;
    if (tripped) f |= PROTO_FLAG_WATCHDOG_TRIPPED;
    if (cmd_seen && !tripped) f |= PROTO_FLAG_MOTORS_ENABLED;
    if ((uint32_t)since(now, last_kick_us) >= KICKER_RECHARGE_US) f |= PROTO_FLAG_KICKER_READY;
    if (catcher) f |= PROTO_FLAG_CATCHER_ON;
    if (link_lost) f |= PROTO_FLAG_LINK_LOST;
    return f;
}

static void send_status(uint32_t now)
{
    proto_msg_t m;
    uint32_t age = cmd_seen ? (uint32_t)since(now, last_cmd_us) / 1000UL : 0xFFFFUL;
    m.type = PROTO_STATUS;
    m.u.status.mcu_time_us = now;
    m.u.status.battery_mv = battery_mv;
    m.u.status.faults = faults;
    m.u.status.flags = flags_now(now);
    m.u.status.kicks = kicks;
    m.u.status.watchdog_trips = trips;
    m.u.status.rx_errors = rx_errors;
    m.u.status.cmd_age_ms = age > 0xFFFFUL ? 0xFFFF : (uint16_t)age;
    send(&m);
}

/* An immediate STATUS when the safety state changes (KICKER_READY excluded: it follows time). */
static void status_if_changed(uint32_t now)
{
    uint8_t f = flags_now(now) & (uint8_t)~PROTO_FLAG_KICKER_READY;
    if (f == last_flags_sent && faults == last_faults_sent) return;
    last_flags_sent = f;
    last_faults_sent = faults;
    send_status(now);
}

static void send_identity(uint32_t nonce)
{
    proto_msg_t m;
    m.type = PROTO_IDENTITY;
    m.u.identity.nonce = nonce;
    m.u.identity.fw_major = FW_MAJOR;
    m.u.identity.fw_minor = FW_MINOR;
    m.u.identity.fw_patch = FW_PATCH;
    m.u.identity.board = hal_board();
    m.u.identity.ticks_per_rev = encoders_ticks_per_rev();
    m.u.identity.watchdog_timeout_ms = cfg.watchdog_timeout_ms;
    m.u.identity.capabilities = (uint8_t)(CAP_KICKER | CAP_CATCHER | CAP_BALL | CAP_BUTTONS |
                                          CAP_BATTERY | (imu_ok ? CAP_IMU : 0));
    m.u.identity.reset_cause = hal_reset_cause();
    send(&m);
}

static uint16_t clamp16(uint16_t v, uint16_t lo, uint16_t hi) { return v < lo ? lo : v > hi ? hi : v; }

static void apply_config(const proto_config_t *c, uint32_t now)
{
    proto_msg_t m;
    cfg.watchdog_timeout_ms = clamp16(c->watchdog_timeout_ms, 20, 5000);
    cfg.link_timeout_ms = clamp16(c->link_timeout_ms, 100, 10000);
    cfg.odometry_period_ms = clamp16(c->odometry_period_ms, 5, 1000);
    cfg.imu_period_ms = clamp16(c->imu_period_ms, 0, 1000);
    cfg.status_period_ms = clamp16(c->status_period_ms, 10, 5000);
    next_odo = next_imu = next_status = now;
    m.type = PROTO_CONFIG_ACK;
    m.u.config = cfg;
    send(&m);
}

static void handle(const proto_msg_t *m, uint32_t now)
{
    proto_msg_t r;
    uint8_t i;
    last_rx_us = now;
    rx_seen = 1;
    link_lost = 0;
    switch (m->type) {
    case PROTO_WHEEL_SPEEDS:
        for (i = 0; i < 4; i++) {
            float w = m->u.wheel_speeds.wheel_rad_s[i];
            cmd[i] = w > MAX_WHEEL_RAD_S ? MAX_WHEEL_RAD_S : w < -MAX_WHEEL_RAD_S ? -MAX_WHEEL_RAD_S : w;
        }
        motors_set(cmd);
        last_cmd_us = now;
        cmd_seen = 1;
        tripped = 0;
        break;
    case PROTO_HEARTBEAT:
        r.type = PROTO_HEARTBEAT_ACK;
        r.u.heartbeat_ack.token = m->u.heartbeat.token;
        r.u.heartbeat_ack.mcu_time_us = now;
        send(&r);
        break;
    case PROTO_IDENTITY_REQUEST:
        send_identity(m->u.identity_request.nonce);
        /* A (re)connecting host gets the input state at once, as its baseline. */
        last_btn_sent = last_ball_sent = last_flags_sent = 0xFF;
        break;
    case PROTO_SET_CONFIG: apply_config(&m->u.config, now); break;
    case PROTO_KICK:
        if (!tripped && (flags_now(now) & PROTO_FLAG_KICKER_READY)) {
            hal_kick(m->u.kick.pulse_ms);
            kicks++;
            last_kick_us = now;
        }
        break;
    case PROTO_CATCHER:
        catcher = m->u.catcher.duty_permille;
        hal_catcher(catcher);
        break;
    default: break; /* MCU -> host types arriving here are ignored */
    }
}

static void check_timeouts(uint32_t now)
{
    static const float zero[4] = {0, 0, 0, 0};
    if (cmd_seen && !tripped && since(now, last_cmd_us) >= (int32_t)cfg.watchdog_timeout_ms * 1000L) {
        tripped = 1;
        trips++;
        memset(cmd, 0, sizeof cmd);
        motors_set(zero);
    }
    if (rx_seen && !link_lost && since(now, last_rx_us) >= (int32_t)cfg.link_timeout_ms * 1000L) {
        link_lost = 1;
        catcher = 0;
        hal_catcher(0);
    }
}

/* Every odometry period: is a commanded wheel not turning? (same rule as mcu_model.py) */
static void check_stall(uint32_t now, const int32_t ticks[4])
{
    float dt = (float)since(now, stall_prev_us) * 1e-6f;
    if (dt <= 0) return;
    for (uint8_t i = 0; i < 4; i++) {
        float speed = (float)(ticks[i] - stall_prev[i]) * TWO_PI / (float)encoders_ticks_per_rev() / dt;
        float c = cmd[i] < 0 ? -cmd[i] : cmd[i];
        float s = speed < 0 ? -speed : speed;
        uint16_t bit = (uint16_t)(PROTO_FAULT_MOTOR0_STALL << i);
        if (c >= STALL_MIN_CMD_RAD_S && s < STALL_RATIO * c) {
            if (!stall_timing[i]) { stall_timing[i] = 1; stall_since[i] = stall_prev_us; }
            if ((uint32_t)since(now, stall_since[i]) >= STALL_DETECT_US) faults |= bit;
        } else {
            stall_timing[i] = 0;
            faults &= (uint16_t)~bit;
        }
        stall_prev[i] = ticks[i];
    }
    stall_prev_us = now;
}

static void sample_inputs(uint32_t now)
{
    uint8_t raw = hal_buttons() & 1;
    if (raw != btn_raw_prev) { btn_raw_prev = raw; btn_changed_us = now; }
    if (raw != btn_stable && (uint32_t)since(now, btn_changed_us) >= DEBOUNCE_US) {
        btn_stable = raw;
        if (raw) presses++;
    }
    ball_raw = hal_ball_raw();
    battery_mv = hal_battery_mv();
    if (battery_mv < BATTERY_LOW_MV) faults |= PROTO_FAULT_BATTERY_LOW;
    else faults &= (uint16_t)~PROTO_FAULT_BATTERY_LOW;
    if (hal_uart_take_overflow()) faults |= PROTO_FAULT_RX_OVERFLOW; /* latched until reset */
}

static uint8_t due(uint32_t now, uint32_t *next, uint32_t period_us)
{
    if (!period_us || since(now, *next) < 0) return 0;
    *next += period_us;
    if (since(now, *next) >= 0) *next = now + period_us; /* skip missed slots, no bursts */
    return 1;
}

static void telemetry(uint32_t now)
{
    proto_msg_t m;
    if (due(now, &next_odo, cfg.odometry_period_ms * 1000UL)) {
        m.type = PROTO_ODOMETRY;
        m.u.odometry.mcu_time_us = now;
        encoders_read(m.u.odometry.ticks);
        check_stall(now, m.u.odometry.ticks);
        send(&m);
    }
    if (imu_ok && due(now, &next_imu, cfg.imu_period_ms * 1000UL)) {
        m.type = PROTO_IMU_RAW;
        m.u.imu_raw.mcu_time_us = now;
        if (imu_read(m.u.imu_raw.accel, m.u.imu_raw.gyro, &m.u.imu_raw.temp)) {
            faults &= (uint16_t)~PROTO_FAULT_IMU_FAIL;
            send(&m);
        } else {
            faults |= PROTO_FAULT_IMU_FAIL;
        }
    }
    if (due(now, &next_buttons, BUTTONS_PERIOD_US) || btn_stable != last_btn_sent ||
        presses != last_presses_sent) {
        last_btn_sent = btn_stable;
        last_presses_sent = presses;
        m.type = PROTO_BUTTONS;
        m.u.buttons.mcu_time_us = now;
        m.u.buttons.state = btn_stable;
        m.u.buttons.heading_presses = presses;
        send(&m);
    }
    uint8_t present = ball_raw > BALL_THRESHOLD_RAW;
    if (due(now, &next_ball, BALL_PERIOD_US) || present != last_ball_sent) {
        last_ball_sent = present;
        m.type = PROTO_BALL;
        m.u.ball.mcu_time_us = now;
        m.u.ball.present = present;
        m.u.ball.raw = ball_raw;
        send(&m);
    }
    if (due(now, &next_status, cfg.status_period_ms * 1000UL)) send_status(now);
}

void mcu_init(void)
{
    uint32_t now;
    proto_rx_init(&rx);
    cfg.watchdog_timeout_ms = 200;
    cfg.link_timeout_ms = 1000;
    cfg.odometry_period_ms = 10;
    cfg.imu_period_ms = 5;
    cfg.status_period_ms = 100;
    imu_ok = imu_init();
    now = hal_micros();
    last_kick_us = now - KICKER_RECHARGE_US;
    next_odo = next_imu = next_status = next_buttons = next_ball = next_input = now;
    stall_prev_us = now;
    sample_inputs(now);
    {
        static const uint8_t delim = 0x00; /* end any half frame the host holds */
        hal_uart_write(&delim, 1);
    }
    send_identity(0); /* unsolicited: "I (re)booted" */
}

void mcu_poll(void)
{
    int c;
    proto_msg_t m;
    uint32_t now = hal_micros();
    while ((c = hal_uart_getc()) >= 0) {
        int r = proto_rx_byte(&rx, (uint8_t)c, &m, PROTO_F_ANY_VERSION_IDREQ);
        if (r > 0) handle(&m, now);
        else if (r < 0) rx_errors++;
    }
    now = hal_micros();
    check_timeouts(now);
    motors_update(now);
    hal_kick_update(now);
    if (due(now, &next_input, INPUT_PERIOD_US)) sample_inputs(now);
    telemetry(now);
    status_if_changed(now);
}
