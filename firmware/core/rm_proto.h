/* RhoMorph protocol v1 (docs/protocol.md): CRC-16/CCITT-FALSE, COBS, frames, a streaming decoder.
 * Portable C99: no allocation, no I/O; compiled for the ATmega328P and for the host. */
#ifndef RM_PROTO_H
#define RM_PROTO_H

#include <stdint.h>
#include <stddef.h>

#define RM_PROTOCOL_VERSION 1u
#define RM_HEADER_LEN 7u
#define RM_CRC_LEN 2u
#define RM_MAX_PAYLOAD 240u
#define RM_MAX_RAW (RM_HEADER_LEN + RM_MAX_PAYLOAD + RM_CRC_LEN)   /* 249 */
#define RM_MAX_ENCODED (RM_MAX_RAW + 2u)                           /* 251: a longer run is an overrun */
#define RM_RADIO_MAX 32u
#define RM_GW_ID_LEN 16u                  /* HELLO gateway_id: ASCII, NUL padded (§3) */
#define RM_HELLO_IDENTITY_LEN 20u         /* the identity block: gateway_id[16], session:u32 */
#define RM_MODULE_GATEWAY 0u
#define RM_MODULE_BROADCAST 0xFFFFu

enum rm_type {
    RM_PING = 0x01, RM_HELLO = 0x02,
    RM_SERVO_TARGET = 0x10, RM_MAGNET = 0x11, RM_TELEMETRY_RATE = 0x12, RM_SERVO_HOLD = 0x13,
    RM_TELEMETRY = 0x20, RM_ACK = 0x30, RM_NACK = 0x31, RM_GATEWAY_STATUS = 0x40
};

enum rm_nack {
    RM_NACK_UNKNOWN_MODULE = 1, RM_NACK_BAD_PAYLOAD = 2, RM_NACK_RADIO_LOST = 3,
    RM_NACK_QUEUE_FULL = 4, RM_NACK_BAD_VERSION = 5, RM_NACK_UNKNOWN_TYPE = 6
};

enum rm_magnet_action { RM_MAG_KEEP = 0, RM_MAG_HOLD = 1, RM_MAG_RELEASE = 2, RM_MAG_INVALID = 3 };

/* telemetry flags (rhomorph_msgs/ModuleTelemetry FAULT_*) */
#define RM_FLAG_ENCODER 1u
#define RM_FLAG_SERVO_STALL 2u
#define RM_FLAG_LOW_BATTERY 4u
#define RM_FLAG_BROWNOUT 8u
#define RM_FLAG_RADIO 16u
#define RM_FLAG_MAGNET 64u   /* 32 is STALE, set by the PC */

#define RM_TELEMETRY_BODY 21u
#define RM_TELEMETRY_RADIO (3u + RM_TELEMETRY_BODY)  /* 24 */

/* little-endian field access (the AVR's order; explicit so the host's order does not matter) */
static inline uint16_t rm_get16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static inline uint32_t rm_get32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline void rm_put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void rm_put32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}

uint16_t rm_crc16(const uint8_t *data, size_t n, uint16_t crc);
/* COBS: out needs n + n/254 + 1 bytes; returns the encoded length (no 0x00 in it). */
size_t rm_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* returns the decoded length, or -1 if `in` is not valid COBS; out needs n bytes. */
int rm_cobs_decode(const uint8_t *in, size_t n, uint8_t *out);

/* Wire bytes of one frame: COBS(header|payload|crc) 0x00 (no leading delimiter); out needs
 * len + 12 bytes. Returns the number of bytes written, 0 if len > RM_MAX_PAYLOAD. */
size_t rm_frame_encode(uint8_t type, uint16_t seq, uint16_t module, const uint8_t *payload,
                       uint8_t len, uint8_t *out);

/* Payload size a type must have (after the header); -1: variable/unknown (see rm_payload_ok). */
int rm_payload_ok(uint8_t type, uint16_t module, const uint8_t *payload, uint8_t len);


typedef struct {
    uint16_t frames, cobs, short_, crc, version, length, type, overrun;
} rm_dec_stats_t;

/* A streaming decoder keeping at most RM_DEC_CAP encoded bytes: a longer frame that still ends
 * within RM_MAX_ENCODED bytes is dropped as `length` (the gateway accepts only short frames). */
#ifndef RM_DEC_CAP
#define RM_DEC_CAP 64u
#endif
/* a decoded frame: its payload fits the decoder's buffer */
typedef struct {
    uint8_t type, len;
    uint16_t seq, module;
    uint8_t payload[RM_DEC_CAP];
} rm_frame_t;

typedef struct {
    uint8_t buf[RM_DEC_CAP];
    uint16_t n;          /* bytes in the current run (may exceed RM_DEC_CAP) */
    uint8_t overrun;     /* discarding until the next 0x00 */
    const uint8_t *accept; /* 0-terminated list of accepted types, or NULL = every known type */
    rm_dec_stats_t stats;
} rm_decoder_t;

void rm_dec_init(rm_decoder_t *d, const uint8_t *accept);
/* Feed one byte; returns 1 when it completed a valid frame (written to *f), else 0. */
int rm_dec_feed(rm_decoder_t *d, uint8_t byte, rm_frame_t *f);
uint16_t rm_dec_dropped(const rm_decoder_t *d);

#endif
