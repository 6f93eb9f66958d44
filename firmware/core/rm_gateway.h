/* RhoMorph radio gateway logic (docs/protocol.md §3-§6), portable and free of I/O:
 * serial bytes go in through rm_gw_rx_byte, frames come out through the write callback,
 * the caller performs each radio exchange that rm_gw_next_radio asks for. */
#ifndef RM_GATEWAY_H
#define RM_GATEWAY_H

#include "rm_proto.h"
#include "rm_config.h"

typedef void (*rm_write_fn)(void *ctx, const uint8_t *data, uint16_t n);

typedef struct {
    uint32_t sent, acked, retries, lost, duplicates;
} rm_radio_stats_t;

typedef struct {
    uint16_t id;
    uint16_t period_ms;     /* 0: not polled */
    uint32_t next_due_ms;
    rm_radio_stats_t st;
} rm_gw_module_t;

typedef struct {
    uint8_t type, len;
    uint16_t seq, module;
    uint8_t payload[6];
} rm_gw_cmd_t;

typedef struct {
    uint16_t module;
    uint8_t len, arc;          /* arc: auto-retransmit count for this exchange */
    uint8_t is_command;
    uint8_t payload[12];       /* type, seq, body (commands at most 9 bytes) */
} rm_radio_job_t;

typedef struct {
    rm_decoder_t dec;
    rm_gw_module_t mod[RM_GW_MAX_MODULES];
    uint8_t n_modules;
    rm_gw_cmd_t queue[RM_GW_WINDOW];
    uint8_t q_head, q_len;
    uint16_t dup_module[RM_GW_DUP_TABLE], dup_seq[RM_GW_DUP_TABLE];
    uint8_t dup_next, dup_len;
    uint16_t seq;              /* the gateway's own frames */
    uint16_t poll_seq;
    uint32_t boot_ms, last_ms;
    uint32_t credit;           /* radio slot budget, in 1/1000 slot */
    uint16_t slots_this_s, slots_last_s;
    uint32_t next_status_ms;
    uint8_t status_cursor;     /* 0 = gateway frame due, 1..n = module frames due, 0xFF idle */
    uint8_t lead;              /* next frame opens a batch: precede it with 0x00 */
    uint8_t job_busy;
    rm_radio_job_t job;
    uint16_t rx_overflow;      /* bytes lost by the UART ring (the HAL counts them here) */
    uint16_t bad_ack_payloads; /* ACK payloads that were not a valid TELEMETRY */
    uint16_t queue_full;
    char gateway_id[RM_GW_ID_LEN]; /* HELLO's identity block; gateway_id[0] == 0: none (older firmware) */
    uint32_t session;          /* 0 on a real gateway; the host build takes a launch's token */
    rm_write_fn write;
    void *ctx;
} rm_gateway_t;

/* Reset (the Nano's boot): forget everything, send 0x00 + HELLO (reason reset, seq 0).
 * gateway_id (at most RM_GW_ID_LEN chars; NULL or "": a HELLO without the identity block, as
 * older firmware sends) and session (0 on real hardware) go into every HELLO (§3, §5). */
void rm_gw_init(rm_gateway_t *g, const uint16_t *ids, uint8_t n, const char *gateway_id,
                uint32_t session, uint32_t now_ms, rm_write_fn write, void *ctx);
/* One byte from the PC. */
void rm_gw_rx_byte(rm_gateway_t *g, uint8_t byte, uint32_t now_ms);
/* Periodic work (GATEWAY_STATUS); call every loop. */
void rm_gw_tick(rm_gateway_t *g, uint32_t now_ms);
/* The next radio exchange due now (a command first, else the earliest-due poll); 1 if any.
 * At most RM_RADIO_SLOTS_PER_S are handed out per second. */
int rm_gw_next_radio(rm_gateway_t *g, uint32_t now_ms, rm_radio_job_t *job);
/* Outcome of that exchange: attempts 1..arc+1 if the auto-ACK came back (with `ack` of
 * ack_len bytes, its payload), 0 if lost after the last retransmission. */
void rm_gw_radio_done(rm_gateway_t *g, uint32_t now_ms, uint8_t attempts, const uint8_t *ack,
                      uint8_t ack_len);

int rm_gw_module_index(const rm_gateway_t *g, uint16_t id);
uint32_t rm_gw_sizeof(void);

#endif
