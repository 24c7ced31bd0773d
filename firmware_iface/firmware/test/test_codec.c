/*
 * Host unit test of the C codec against the shared vectors (../../vectors/protocol_v1.json),
 * the same file the Python tests read. Usage: test_codec VECTORS.json
 * Prints one line per check and a closing "N passed, N failed" line; exit 0 iff all pass.
 */
#include <cjson/cJSON.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../src/proto.h"

static int passed, failed;

#define CHECK(cond, ...)                                                                       \
    do {                                                                                   \
        if (cond) {                                                                        \
            passed++;                                                                      \
        } else {                                                                           \
            failed++;                                                                      \
            printf("FAIL %s:%d: ", __FILE__, __LINE__);                                     \
            printf(__VA_ARGS__);                                                           \
            printf("\n");                                                                  \
        }                                                                                  \
    } while (0)

/* Field tables: JSON name -> place in proto_msg_t (the test's view of the layouts). */
enum kind { U8, U16, U32, I16, I32, F32 };
typedef struct { const char *name; enum kind kind; size_t offset; int count; } field_t;
typedef struct { const char *type; uint8_t id; field_t fields[10]; } layout_t;

/* FN(json name, member path in proto_msg_t.u, kind, count) */
#define FN(name, path, kind, count) {name, kind, offsetof(proto_msg_t, u.path), count}

static const layout_t LAYOUTS[] = {
    {"IDENTITY_REQUEST", PROTO_IDENTITY_REQUEST, {FN("nonce", identity_request.nonce, U32, 1)}},
    {"WHEEL_SPEEDS", PROTO_WHEEL_SPEEDS, {FN("wheel_rad_s", wheel_speeds.wheel_rad_s, F32, 4)}},
    {"HEARTBEAT", PROTO_HEARTBEAT, {FN("token", heartbeat.token, U32, 1)}},
    {"KICK", PROTO_KICK, {FN("pulse_ms", kick.pulse_ms, U16, 1)}},
    {"CATCHER", PROTO_CATCHER, {FN("duty_permille", catcher.duty_permille, I16, 1)}},
#define CONFIG_FIELDS                                                                          \
    {FN("watchdog_timeout_ms", config.watchdog_timeout_ms, U16, 1),                         \
     FN("link_timeout_ms", config.link_timeout_ms, U16, 1),                                 \
     FN("odometry_period_ms", config.odometry_period_ms, U16, 1),                           \
     FN("imu_period_ms", config.imu_period_ms, U16, 1),                                     \
     FN("status_period_ms", config.status_period_ms, U16, 1)}
    {"SET_CONFIG", PROTO_SET_CONFIG, CONFIG_FIELDS},
    {"CONFIG_ACK", PROTO_CONFIG_ACK, CONFIG_FIELDS},
    {"IDENTITY", PROTO_IDENTITY,
     {FN("nonce", identity.nonce, U32, 1), FN("fw_major", identity.fw_major, U8, 1),
      FN("fw_minor", identity.fw_minor, U8, 1), FN("fw_patch", identity.fw_patch, U8, 1),
      FN("board", identity.board, U8, 1), FN("ticks_per_rev", identity.ticks_per_rev, U32, 1),
      FN("watchdog_timeout_ms", identity.watchdog_timeout_ms, U16, 1),
      FN("capabilities", identity.capabilities, U8, 1),
      FN("reset_cause", identity.reset_cause, U8, 1)}},
    {"ODOMETRY", PROTO_ODOMETRY,
     {FN("mcu_time_us", odometry.mcu_time_us, U32, 1), FN("ticks", odometry.ticks, I32, 4)}},
    {"IMU_RAW", PROTO_IMU_RAW,
     {FN("mcu_time_us", imu_raw.mcu_time_us, U32, 1), FN("accel", imu_raw.accel, I16, 3),
      FN("gyro", imu_raw.gyro, I16, 3), FN("temp", imu_raw.temp, I16, 1)}},
    {"BUTTONS", PROTO_BUTTONS,
     {FN("mcu_time_us", buttons.mcu_time_us, U32, 1), FN("state", buttons.state, U8, 1),
      FN("heading_presses", buttons.heading_presses, U16, 1)}},
    {"BALL", PROTO_BALL,
     {FN("mcu_time_us", ball.mcu_time_us, U32, 1), FN("present", ball.present, U8, 1),
      FN("raw", ball.raw, U16, 1)}},
    {"STATUS", PROTO_STATUS,
     {FN("mcu_time_us", status.mcu_time_us, U32, 1), FN("battery_mv", status.battery_mv, U16, 1),
      FN("faults", status.faults, U16, 1), FN("flags", status.flags, U8, 1),
      FN("kicks", status.kicks, U8, 1), FN("watchdog_trips", status.watchdog_trips, U16, 1),
      FN("rx_errors", status.rx_errors, U16, 1), FN("cmd_age_ms", status.cmd_age_ms, U16, 1)}},
    {"HEARTBEAT_ACK", PROTO_HEARTBEAT_ACK,
     {FN("token", heartbeat_ack.token, U32, 1),
      FN("mcu_time_us", heartbeat_ack.mcu_time_us, U32, 1)}},
};

static const layout_t *layout_of(const char *type)
{
    for (size_t i = 0; i < sizeof LAYOUTS / sizeof LAYOUTS[0]; i++)
        if (strcmp(LAYOUTS[i].type, type) == 0) return &LAYOUTS[i];
    return NULL;
}

static size_t kind_size(enum kind k)
{
    switch (k) {
    case U8: return 1;
    case U16: case I16: return 2;
    default: return 4;
    }
}

/* Store a JSON number into the struct, or compare it; returns 1 on equality. */
static int field_io(proto_msg_t *m, const field_t *f, int idx, double v, int store)
{
    char *p = (char *)m + f->offset + (size_t)idx * kind_size(f->kind);
    switch (f->kind) {
    case U8: { uint8_t x = (uint8_t)v; if (store) memcpy(p, &x, 1); else { memcpy(&x, p, 1); return x == (uint8_t)v; } break; }
    case U16: { uint16_t x = (uint16_t)v; if (store) memcpy(p, &x, 2); else { memcpy(&x, p, 2); return x == (uint16_t)v; } break; }
    case I16: { int16_t x = (int16_t)v; if (store) memcpy(p, &x, 2); else { memcpy(&x, p, 2); return x == (int16_t)v; } break; }
    case U32: { uint32_t x = (uint32_t)v; if (store) memcpy(p, &x, 4); else { memcpy(&x, p, 4); return x == (uint32_t)v; } break; }
    case I32: { int32_t x = (int32_t)v; if (store) memcpy(p, &x, 4); else { memcpy(&x, p, 4); return x == (int32_t)v; } break; }
    case F32: { float x = (float)v; if (store) memcpy(p, &x, 4); else { memcpy(&x, p, 4); return x == (float)v; } break; }
    }
    return 1;
}

/* Walk every field of a vector; store or compare. Returns the number of mismatches. */
static int walk(proto_msg_t *m, const layout_t *lay, const cJSON *fields, int store)
{
    int bad = 0;
    for (int i = 0; i < 10 && lay->fields[i].name; i++) {
        const field_t *f = &lay->fields[i];
        const cJSON *j = cJSON_GetObjectItemCaseSensitive(fields, f->name);
        if (!j) { printf("  vector lacks field %s\n", f->name); bad++; continue; }
        for (int k = 0; k < f->count; k++) {
            const cJSON *e = f->count == 1 ? j : cJSON_GetArrayItem(j, k);
            if (!e || !cJSON_IsNumber(e)) { bad++; continue; }
            if (!field_io(m, f, k, e->valuedouble, store)) {
                printf("  field %s[%d] differs from %.17g\n", f->name, k, e->valuedouble);
                bad++;
            }
        }
    }
    return bad;
}

static size_t unhex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = strlen(hex) / 2;
    if (n > cap) n = cap;
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        sscanf(hex + 2 * i, "%2x", &v);
        out[i] = (uint8_t)v;
    }
    return n;
}

static const char *kind_name(int err)
{
    static const char *names[] = {"ok", "cobs", "too_long", "length", "crc", "version", "type", "field", "buffer"};
    return (err >= 0 && err <= 8) ? names[err] : "?";
}

static char *slurp(const char *path)
{
    FILE *fp = fopen(path, "rb");
    if (!fp) return NULL;
    fseek(fp, 0, SEEK_END);
    long n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    if (fread(buf, 1, (size_t)n, fp) != (size_t)n) { fclose(fp); free(buf); return NULL; }
    buf[n] = 0;
    fclose(fp);
    return buf;
}

int main(int argc, char **argv)
{
    if (argc != 2) { fprintf(stderr, "usage: %s VECTORS.json\n", argv[0]); return 2; }
    char *text = slurp(argv[1]);
    if (!text) { fprintf(stderr, "cannot read %s\n", argv[1]); return 2; }
    cJSON *doc = cJSON_Parse(text);
    if (!doc) { fprintf(stderr, "%s is not valid JSON\n", argv[1]); return 2; }

    CHECK(cJSON_GetObjectItem(doc, "protocol_version")->valueint == PROTO_VERSION, "version");
    CHECK(cJSON_GetObjectItem(doc, "max_encoded_bytes")->valueint == PROTO_MAX_ENCODED_BYTES,
          "max_encoded_bytes");
    const cJSON *crc = cJSON_GetObjectItem(doc, "crc");
    uint8_t buf[64], out[64];
    size_t n = unhex(cJSON_GetObjectItem(crc, "input")->valuestring, buf, sizeof buf);
    CHECK(proto_crc16(buf, n) == (uint16_t)cJSON_GetObjectItem(crc, "check")->valueint, "crc check");

    /* Valid vectors: encode from fields == frame; decode(frame) == fields; streaming too. */
    uint8_t stream[4096];
    size_t stream_len = 0;
    int n_valid = 0;
    const cJSON *v;
    cJSON_ArrayForEach(v, cJSON_GetObjectItem(doc, "valid")) {
        const char *name = cJSON_GetObjectItem(v, "name")->valuestring;
        const char *type = cJSON_GetObjectItem(v, "type")->valuestring;
        const layout_t *lay = layout_of(type);
        CHECK(lay != NULL, "%s: unknown type %s", name, type);
        if (!lay) continue;
        uint8_t frame[64];
        size_t fn = unhex(cJSON_GetObjectItem(v, "frame")->valuestring, frame, sizeof frame);
        proto_msg_t m;
        memset(&m, 0, sizeof m);
        m.version = PROTO_VERSION;
        m.type = lay->id;
        m.seq = (uint16_t)cJSON_GetObjectItem(v, "seq")->valueint;
        CHECK(cJSON_GetObjectItem(v, "type_id")->valueint == lay->id, "%s: type id", name);
        walk(&m, lay, cJSON_GetObjectItem(v, "fields"), 1);
        size_t en = proto_encode(&m, out, sizeof out);
        CHECK(en == fn && memcmp(out, frame, fn) == 0, "%s: encode differs", name);

        proto_msg_t d;
        memset(&d, 0, sizeof d);
        int err = proto_decode(frame, fn - 1, &d, 0);
        CHECK(err == PROTO_OK, "%s: decode error %s", name, kind_name(err));
        CHECK(d.type == lay->id && d.seq == m.seq && d.version == PROTO_VERSION, "%s: header", name);
        CHECK(walk(&d, lay, cJSON_GetObjectItem(v, "fields"), 0) == 0, "%s: decoded fields", name);
        memcpy(stream + stream_len, frame, fn);
        stream_len += fn;
        n_valid++;
    }

    /* All valid frames as one byte stream through the streaming receiver. */
    proto_rx_t rx;
    proto_rx_init(&rx);
    int got = 0, errors = 0;
    for (size_t i = 0; i < stream_len; i++) {
        proto_msg_t d;
        int r = proto_rx_byte(&rx, stream[i], &d, 0);
        if (r > 0) got++;
        if (r < 0) errors++;
    }
    CHECK(got == n_valid && errors == 0, "stream: %d of %d decoded, %d errors", got, n_valid, errors);

    /* Malformed vectors: the same error kind as Python, one-shot and streaming, and the
     * receiver decodes the next good frame right after. */
    const cJSON *good = cJSON_GetArrayItem(cJSON_GetObjectItem(doc, "valid"), 5);
    uint8_t good_frame[64];
    size_t good_n = unhex(cJSON_GetObjectItem(good, "frame")->valuestring, good_frame, sizeof good_frame);
    cJSON_ArrayForEach(v, cJSON_GetObjectItem(doc, "malformed")) {
        const char *name = cJSON_GetObjectItem(v, "name")->valuestring;
        const char *kind = cJSON_GetObjectItem(v, "kind")->valuestring;
        uint8_t frame[128];
        size_t fn = unhex(cJSON_GetObjectItem(v, "frame")->valuestring, frame, sizeof frame);
        proto_msg_t d;
        int err = proto_decode(frame, fn - 1, &d, 0);
        CHECK(strcmp(kind_name(err), kind) == 0, "%s: decode gave %s, want %s", name, kind_name(err), kind);
        proto_rx_init(&rx);
        int first_err = 0, msgs = 0;
        for (size_t i = 0; i < fn; i++) {
            int r = proto_rx_byte(&rx, frame[i], &d, 0);
            if (r < 0 && !first_err) first_err = -r;
            if (r > 0) msgs++;
        }
        CHECK(msgs == 0 && strcmp(kind_name(first_err), kind) == 0, "%s: stream gave %s, want %s",
              name, kind_name(first_err), kind);
        int ok = 0;
        for (size_t i = 0; i < good_n; i++)
            if (proto_rx_byte(&rx, good_frame[i], &d, 0) > 0) ok = 1;
        CHECK(ok, "%s: no resync on the next frame", name);
    }

    /* The MCU's flag: an IDENTITY_REQUEST of another version is still answered. */
    {
        proto_msg_t m = {0};
        m.version = 2;
        m.type = PROTO_IDENTITY_REQUEST;
        m.u.identity_request.nonce = 7;
        size_t en = proto_encode(&m, out, sizeof out);
        proto_msg_t d;
        CHECK(proto_decode(out, en - 1, &d, 0) == PROTO_ERR_VERSION, "v2 idreq rejected by default");
        CHECK(proto_decode(out, en - 1, &d, PROTO_F_ANY_VERSION_IDREQ) == PROTO_OK &&
                  d.version == 2 && d.u.identity_request.nonce == 7,
              "v2 idreq accepted with PROTO_F_ANY_VERSION_IDREQ");
    }

    cJSON_Delete(doc);
    free(text);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
