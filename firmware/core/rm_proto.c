/* RhoMorph protocol v1 codec (docs/protocol.md §2, §3). */
#include "rm_proto.h"
#include <string.h>

uint16_t rm_crc16(const uint8_t *data, size_t n, uint16_t crc)
{
    /* CRC-16/CCITT-FALSE: poly 0x1021, MSB first (= avr-libc's _crc_xmodem_update) */
    while (n--) {
        crc ^= (uint16_t)(*data++) << 8;
        for (uint8_t i = 0; i < 8; i++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t rm_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t o = 1, code_at = 0;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF) {        /* 254 non-zero bytes: a full block, no implied zero */
                out[code_at] = code;
                if (i + 1 == n)
                    return o;            /* the data ends with the full block (as protocol.py) */
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

int rm_cobs_decode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || i + code > n)
            return -1;
        for (uint8_t k = 1; k < code; k++) {
            if (in[i + k] == 0)
                return -1;
            out[o++] = in[i + k];
        }
        i += code;
        if (code < 0xFF && i < n)
            out[o++] = 0;
    }
    return (int)o;
}

size_t rm_frame_encode(uint8_t type, uint16_t seq, uint16_t module, const uint8_t *payload,
                       uint8_t len, uint8_t *out)
{
    /* COBS over the virtual sequence header | payload | crc: no copy of the raw frame
     * (RAM is 2 KB); a raw frame of at most 249 bytes needs exactly one code byte per zero */
    if (len > RM_MAX_PAYLOAD)
        return 0;
    uint8_t hdr[RM_HEADER_LEN + RM_CRC_LEN];
    hdr[0] = RM_PROTOCOL_VERSION;
    hdr[1] = type;
    hdr[2] = len;
    rm_put16(hdr + 3, seq);
    rm_put16(hdr + 5, module);
    uint16_t crc = rm_crc16(hdr, RM_HEADER_LEN, 0xFFFFu);
    crc = rm_crc16(payload, len, crc);
    rm_put16(hdr + RM_HEADER_LEN, crc);
    size_t total = RM_HEADER_LEN + (size_t)len + RM_CRC_LEN, o = 1, code_at = 0;
    uint8_t code = 1;
    for (size_t i = 0; i < total; i++) {
        uint8_t b = i < RM_HEADER_LEN ? hdr[i]
                  : i < RM_HEADER_LEN + (size_t)len ? payload[i - RM_HEADER_LEN]
                  : hdr[i - len];
        if (b == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = b;
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    out[o++] = 0;
    return o;
}

int rm_payload_ok(uint8_t type, uint16_t module, const uint8_t *p, uint8_t len)
{
    switch (type) {
    case RM_PING:
    case RM_SERVO_HOLD:
        return len == 0;
    case RM_SERVO_TARGET:
        return len == 6;
    case RM_MAGNET:
        if (len != 1)
            return 0;
        for (uint8_t k = 0; k < 4; k++)
            if (((p[0] >> (2 * k)) & 3u) == RM_MAG_INVALID)
                return 0;       /* as protocol.py: action 3 makes the frame invalid (dropped) */
        return 1;
    case RM_TELEMETRY_RATE:
        return len == 2;
    case RM_TELEMETRY:
        return len == RM_TELEMETRY_BODY && rm_get16(p + 4) < 4096u && p[14] < 16u;
    case RM_ACK:
    case RM_NACK:
        return len == 1 && (type == RM_ACK || (p[0] >= 1 && p[0] <= 6));
    case RM_HELLO:
        /* without or with the identity block (gateway_id[16], session:u32), §3 */
        return len >= 14 && (len == 14u + 2u * p[13] || len == 14u + 2u * p[13] + RM_HELLO_IDENTITY_LEN);
    case RM_GATEWAY_STATUS:
        return len == (module == RM_MODULE_GATEWAY ? 11 : 20);
    default:
        return 0;
    }
}

void rm_dec_init(rm_decoder_t *d, const uint8_t *accept)
{
    memset(d, 0, sizeof *d);
    d->accept = accept;
}

uint16_t rm_dec_dropped(const rm_decoder_t *d)
{
    const rm_dec_stats_t *s = &d->stats;
    return (uint16_t)(s->cobs + s->short_ + s->crc + s->version + s->length + s->type + s->overrun);
}

static int known_type(uint8_t t)
{
    switch (t) {
    case RM_PING: case RM_HELLO: case RM_SERVO_TARGET: case RM_MAGNET: case RM_TELEMETRY_RATE:
    case RM_SERVO_HOLD: case RM_TELEMETRY: case RM_ACK: case RM_NACK: case RM_GATEWAY_STATUS:
        return 1;
    default:
        return 0;
    }
}

static int parse(rm_decoder_t *d, rm_frame_t *f)
{
    uint8_t raw[RM_DEC_CAP];
    rm_dec_stats_t *s = &d->stats;
    int n = rm_cobs_decode(d->buf, d->n, raw);
    if (n < 0) { s->cobs++; return 0; }
    if (n < (int)(RM_HEADER_LEN + RM_CRC_LEN)) { s->short_++; return 0; }
    int body = n - (int)RM_CRC_LEN;
    if (rm_crc16(raw, (size_t)body, 0xFFFFu) != rm_get16(raw + body)) { s->crc++; return 0; }
    if (raw[0] != RM_PROTOCOL_VERSION) { s->version++; return 0; }
    if (raw[2] != body - (int)RM_HEADER_LEN) { s->length++; return 0; }
    uint8_t type = raw[1];
    int ok = known_type(type);
    if (ok && d->accept) {
        ok = 0;
        for (const uint8_t *a = d->accept; *a; a++)
            ok |= (*a == type);
    }
    if (!ok) { s->type++; return 0; }
    uint16_t module = rm_get16(raw + 5);
    if (!rm_payload_ok(type, module, raw + RM_HEADER_LEN, raw[2])) { s->length++; return 0; }
    f->type = type;
    f->len = raw[2];
    f->seq = rm_get16(raw + 3);
    f->module = module;
    memcpy(f->payload, raw + RM_HEADER_LEN, raw[2]);
    s->frames++;
    return 1;
}

int rm_dec_feed(rm_decoder_t *d, uint8_t byte, rm_frame_t *f)
{
    if (byte != 0) {
        if (d->overrun)
            return 0;
        if (d->n < RM_DEC_CAP)
            d->buf[d->n] = byte;
        if (++d->n > RM_MAX_ENCODED) {   /* more than 251 bytes without a delimiter */
            d->overrun = 1;
            d->stats.overrun++;
        }
        return 0;
    }
    int got = 0;
    if (d->overrun) {
        d->overrun = 0;               /* resynchronised: this 0x00 ends the discarded run */
    } else if (d->n > RM_DEC_CAP) {
        d->stats.length++;            /* a valid-looking run too long for any frame we accept */
    } else if (d->n > 0) {
        got = parse(d, f);
    }
    d->n = 0;
    return got;
}
