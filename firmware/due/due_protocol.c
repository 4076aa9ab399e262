/* Telemetry and command protocol (see protocol.h for the wire format). */
#include "due_protocol.h"

#include <string.h>

uint16_t protocol_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < n; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (int b = 0; b < 8; ++b) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t protocol_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t out_cap)
{
    /* Each block: a code byte k (1..255) then k-1 non-zero data bytes; k < 255 means a
     * zero followed in the source.  Worst case n + n/254 + 1 bytes, required up front. */
    if (out_cap < n + n / 254u + 1u) {
        return 0;
    }
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; ++i) {
        if (in[i] == 0u) {
            out[code_at] = code;
            code = 1;
            code_at = o++;
        } else {
            out[o++] = in[i];
            if (++code == 0xFFu) {
                out[code_at] = code;
                code = 1;
                if (i + 1u == n) {
                    return o; /* a full block ends the input: no final code byte */
                }
                code_at = o++;
            }
        }
    }
    out[code_at] = code;
    return o;
}

long protocol_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_cap)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0u) {
            return -1;
        }
        for (uint8_t k = 1; k < code; ++k) {
            if (i >= n || in[i] == 0u || o >= out_cap) {
                return -1;
            }
            out[o++] = in[i++];
        }
        if (code != 0xFFu && i < n) {
            if (o >= out_cap) {
                return -1;
            }
            out[o++] = 0u;
        }
    }
    return (long)o;
}

size_t protocol_frame_encode(const uint8_t *payload, size_t n, uint8_t *out, size_t out_cap)
{
    uint8_t buf[DUE_PROTOCOL_MAX_PAYLOAD + 2u];
    if (n > DUE_PROTOCOL_MAX_PAYLOAD || out_cap < 2u) {
        return 0;
    }
    memcpy(buf, payload, n);
    uint16_t crc = protocol_crc16(payload, n);
    buf[n] = (uint8_t)(crc & 0xFFu);
    buf[n + 1u] = (uint8_t)(crc >> 8);
    size_t len = protocol_cobs_encode(buf, n + 2u, out, out_cap - 1u);
    if (len == 0u) {
        return 0;
    }
    out[len] = 0u;
    return len + 1u;
}

long protocol_frame_decode(const uint8_t *frame, size_t n, uint8_t *payload, size_t cap)
{
    uint8_t buf[DUE_PROTOCOL_MAX_PAYLOAD + 2u];
    long len = protocol_cobs_decode(frame, n, buf, sizeof buf);
    if (len < 3) {
        return -1;
    }
    size_t m = (size_t)len - 2u;
    uint16_t got = (uint16_t)(buf[m] | ((uint16_t)buf[m + 1u] << 8));
    if (got != protocol_crc16(buf, m) || m > cap) {
        return -1;
    }
    memcpy(payload, buf, m);
    return (long)m;
}

/* ---- little-endian field writers and readers ------------------------------------- */
static uint8_t *put_u8(uint8_t *p, uint8_t v)
{
    *p = v;
    return p + 1;
}
static uint8_t *put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}
static uint8_t *put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; ++i) {
        p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
    }
    return p + 4;
}
static uint8_t *put_i32(uint8_t *p, int32_t v) { return put_u32(p, (uint32_t)v); }
static uint8_t *put_f32(uint8_t *p, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return put_u32(p, u);
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static float get_f32(const uint8_t *p)
{
    uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
                 ((uint32_t)p[3] << 24);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

size_t protocol_telemetry_pack(const struct protocol_telemetry *t, uint8_t *out, size_t cap)
{
    if (cap < 1u + DUE_PROTOCOL_TELEMETRY_BYTES) {
        return 0;
    }
    uint8_t *p = put_u8(out, DUE_PROTOCOL_FRAME_TELEMETRY);
#define DUE_PROTOCOL_X_PUT(name, type, unit, desc) p = put_##type(p, t->name);
    DUE_PROTOCOL_TELEMETRY_FIELDS(DUE_PROTOCOL_X_PUT)
#undef DUE_PROTOCOL_X_PUT
    return (size_t)(p - out);
}

/* In [lo, hi] and finite (NaN fails both comparisons). */
static int in_range(float v, float lo, float hi) { return v >= lo && v <= hi; }

uint8_t protocol_command_parse(const uint8_t *payload, size_t n, struct protocol_command *cmd)
{
    memset(cmd, 0, sizeof *cmd);
    if (n < 3u || payload[0] != DUE_PROTOCOL_FRAME_COMMAND) {
        return DUE_PROTOCOL_ACK_BAD_FRAME;
    }
    cmd->seq = payload[1];
    cmd->id = payload[2];
    const uint8_t *a = payload + 3;
    size_t na = n - 3u;
    switch (cmd->id) {
    case DUE_PROTOCOL_CMD_PING:
    case DUE_PROTOCOL_CMD_ARM:
    case DUE_PROTOCOL_CMD_DISARM:
    case DUE_PROTOCOL_CMD_CLEAR_FAULTS:
        return na == 0u ? DUE_PROTOCOL_ACK_OK : DUE_PROTOCOL_ACK_BAD_LENGTH;
    case DUE_PROTOCOL_CMD_SET_MODE:
        if (na != 1u) {
            return DUE_PROTOCOL_ACK_BAD_LENGTH;
        }
        cmd->mode = a[0];
        return cmd->mode < DUE_PROTOCOL_MODE_COUNT ? DUE_PROTOCOL_ACK_OK : DUE_PROTOCOL_ACK_OUT_OF_RANGE;
    case DUE_PROTOCOL_CMD_SET_ADMITTANCE:
        if (na != 12u) {
            return DUE_PROTOCOL_ACK_BAD_LENGTH;
        }
        cmd->m_a = get_f32(a);
        cmd->b_a = get_f32(a + 4);
        cmd->g_a = get_f32(a + 8);
        return (in_range(cmd->m_a, DUE_PROTOCOL_MA_MIN, DUE_PROTOCOL_MA_MAX) &&
                in_range(cmd->b_a, DUE_PROTOCOL_BA_MIN, DUE_PROTOCOL_BA_MAX) &&
                in_range(cmd->g_a, DUE_PROTOCOL_GA_MIN, DUE_PROTOCOL_GA_MAX))
                   ? DUE_PROTOCOL_ACK_OK
                   : DUE_PROTOCOL_ACK_OUT_OF_RANGE;
    case DUE_PROTOCOL_CMD_SET_ADVANTAGE:
        if (na != 4u) {
            return DUE_PROTOCOL_ACK_BAD_LENGTH;
        }
        cmd->advantage = get_f32(a);
        return in_range(cmd->advantage, DUE_PROTOCOL_ADV_MIN, DUE_PROTOCOL_ADV_MAX)
                   ? DUE_PROTOCOL_ACK_OK
                   : DUE_PROTOCOL_ACK_OUT_OF_RANGE;
    case DUE_PROTOCOL_CMD_SET_DECIMATION:
        if (na != 2u) {
            return DUE_PROTOCOL_ACK_BAD_LENGTH;
        }
        cmd->decimation = get_u16(a);
        return (cmd->decimation >= DUE_PROTOCOL_DECIM_MIN && cmd->decimation <= DUE_PROTOCOL_DECIM_MAX)
                   ? DUE_PROTOCOL_ACK_OK
                   : DUE_PROTOCOL_ACK_OUT_OF_RANGE;
    default:
        return DUE_PROTOCOL_ACK_UNKNOWN;
    }
}

size_t protocol_command_pack(const struct protocol_command *cmd, uint8_t *out, size_t cap)
{
    if (cap < 3u + 12u) {
        return 0;
    }
    uint8_t *p = out;
    p = put_u8(p, DUE_PROTOCOL_FRAME_COMMAND);
    p = put_u8(p, cmd->seq);
    p = put_u8(p, cmd->id);
    switch (cmd->id) {
    case DUE_PROTOCOL_CMD_SET_MODE:
        p = put_u8(p, cmd->mode);
        break;
    case DUE_PROTOCOL_CMD_SET_ADMITTANCE:
        p = put_f32(p, cmd->m_a);
        p = put_f32(p, cmd->b_a);
        p = put_f32(p, cmd->g_a);
        break;
    case DUE_PROTOCOL_CMD_SET_ADVANTAGE:
        p = put_f32(p, cmd->advantage);
        break;
    case DUE_PROTOCOL_CMD_SET_DECIMATION:
        p = put_u16(p, cmd->decimation);
        break;
    default:
        break;
    }
    return (size_t)(p - out);
}

size_t protocol_ack_pack(uint8_t seq, uint8_t id, uint8_t status, uint8_t *out, size_t cap)
{
    if (cap < 4u) {
        return 0;
    }
    out[0] = DUE_PROTOCOL_FRAME_ACK;
    out[1] = seq;
    out[2] = id;
    out[3] = status;
    return 4;
}

int protocol_link_fits(uint32_t baud, uint32_t rate_hz, uint32_t decim, uint32_t frame_bytes)
{
    if (decim == 0u) {
        return 0;
    }
    /* bits per second needed <= 0.9 baud, in integers: 10 * bytes * rate * 10 <= 9 * baud * decim */
    uint64_t need = 100ull * frame_bytes * rate_hz;
    uint64_t have = 9ull * baud * decim;
    return need <= have;
}
