/* RhoMorph radio gateway logic (docs/protocol.md §3-§6). */
#include "rm_gateway.h"
#include <string.h>

static const uint8_t GW_ACCEPT[] = {RM_PING, RM_SERVO_TARGET, RM_MAGNET, RM_TELEMETRY_RATE,
                                    RM_SERVO_HOLD, 0};

static int due(uint32_t now, uint32_t t) { return (int32_t)(now - t) >= 0; }

uint32_t rm_gw_sizeof(void) { return (uint32_t)sizeof(rm_gateway_t); }

int rm_gw_module_index(const rm_gateway_t *g, uint16_t id)
{
    for (uint8_t i = 0; i < g->n_modules; i++)
        if (g->mod[i].id == id)
            return i;
    return -1;
}

static void emit(rm_gateway_t *g, uint8_t type, uint16_t seq, uint16_t module, const uint8_t *p,
                 uint8_t len)
{
    uint8_t out[2 + RM_HEADER_LEN + 14 + 2 * RM_GW_MAX_MODULES + RM_HELLO_IDENTITY_LEN + RM_CRC_LEN + 2];
    uint16_t n = 0;
    if (g->lead) {
        out[n++] = 0;           /* a delimiter opens every batch (§2) */
        g->lead = 0;
    }
    n = (uint16_t)(n + rm_frame_encode(type, seq, module, p, len, out + n));
    g->write(g->ctx, out, n);
}

static uint16_t own_seq(rm_gateway_t *g) { return ++g->seq; }

static void ack(rm_gateway_t *g, uint16_t seq, uint16_t module, uint8_t attempts)
{
    emit(g, RM_ACK, seq, module, &attempts, 1);
}

static void nack(rm_gateway_t *g, uint16_t seq, uint16_t module, uint8_t reason)
{
    emit(g, RM_NACK, seq, module, &reason, 1);
}

static void hello(rm_gateway_t *g, uint8_t reason, uint16_t seq)
{
    uint8_t p[14 + 2 * RM_GW_MAX_MODULES + RM_HELLO_IDENTITY_LEN];
    memset(p, 0, sizeof p);
    p[0] = RM_PROTOCOL_VERSION;
    p[1] = reason;
    memcpy(p + 2, RM_FIRMWARE_ID_GW, sizeof(RM_FIRMWARE_ID_GW) - 1 < 8 ? sizeof(RM_FIRMWARE_ID_GW) - 1 : 8);
    rm_put16(p + 10, RM_RADIO_SLOTS_PER_S);
    p[12] = RM_GW_WINDOW;
    p[13] = g->n_modules;
    for (uint8_t i = 0; i < g->n_modules; i++)
        rm_put16(p + 14 + 2 * i, g->mod[i].id);
    uint8_t len = (uint8_t)(14 + 2 * g->n_modules);
    if (g->gateway_id[0]) {    /* the identity block: the PC proves its peer by it (§5) */
        memcpy(p + len, g->gateway_id, RM_GW_ID_LEN);
        rm_put32(p + len + RM_GW_ID_LEN, g->session);
        len = (uint8_t)(len + RM_HELLO_IDENTITY_LEN);
    }
    emit(g, RM_HELLO, seq, RM_MODULE_GATEWAY, p, len);
}

void rm_gw_init(rm_gateway_t *g, const uint16_t *ids, uint8_t n, const char *gateway_id,
                uint32_t session, uint32_t now_ms, rm_write_fn write, void *ctx)
{
    memset(g, 0, sizeof *g);
    for (uint8_t i = 0; gateway_id && i < RM_GW_ID_LEN && gateway_id[i]; i++)
        g->gateway_id[i] = gateway_id[i];   /* NUL padded (memset), not terminated at 16 */
    g->session = session;
    rm_dec_init(&g->dec, GW_ACCEPT);
    if (n > RM_GW_MAX_MODULES)
        n = RM_GW_MAX_MODULES;
    for (uint8_t i = 0; i < n; i++) {
        if (ids[i] == RM_MODULE_GATEWAY || ids[i] == RM_MODULE_BROADCAST || rm_gw_module_index(g, ids[i]) >= 0)
            continue;           /* not a module id, or listed twice */
        rm_gw_module_t *m = &g->mod[g->n_modules++];
        m->id = ids[i];
        m->period_ms = RM_GW_DEFAULT_PERIOD_MS;
        m->next_due_ms = now_ms;
    }
    g->write = write;
    g->ctx = ctx;
    g->boot_ms = g->last_ms = now_ms;
    g->next_status_ms = now_ms + RM_GW_STATUS_PERIOD_MS;
    g->status_cursor = 0xFF;
    g->credit = 1000;
    g->lead = 1;
    hello(g, 0, 0);             /* HELLO before anything else, after every reset */
}

static int delivered(const rm_gateway_t *g, uint16_t module, uint16_t seq)
{
    for (uint8_t i = 0; i < g->dup_len; i++)
        if (g->dup_module[i] == module && g->dup_seq[i] == seq)
            return 1;
    return 0;
}

static void remember(rm_gateway_t *g, uint16_t module, uint16_t seq)
{
    g->dup_module[g->dup_next] = module;
    g->dup_seq[g->dup_next] = seq;
    g->dup_next = (uint8_t)((g->dup_next + 1) % RM_GW_DUP_TABLE);
    if (g->dup_len < RM_GW_DUP_TABLE)
        g->dup_len++;
}

static void handle(rm_gateway_t *g, const rm_frame_t *f, uint32_t now)
{
    if (f->type == RM_PING) {
        hello(g, 1, f->seq);
        return;
    }
    if (f->type == RM_TELEMETRY_RATE) {
        uint16_t period = rm_get16(f->payload);
        int idx = rm_gw_module_index(g, f->module);
        if (f->module != RM_MODULE_BROADCAST && idx < 0) {
            nack(g, f->seq, f->module, RM_NACK_UNKNOWN_MODULE);
            return;
        }
        for (uint8_t i = 0; i < g->n_modules; i++) {
            if (f->module == RM_MODULE_BROADCAST || i == idx) {
                g->mod[i].period_ms = period;
                g->mod[i].next_due_ms = now;
            }
        }
        ack(g, f->seq, f->module, 0);   /* handled by the gateway: attempts 0 */
        return;
    }
    /* SERVO_TARGET, SERVO_HOLD, MAGNET: over the radio */
    int idx = rm_gw_module_index(g, f->module);
    if (idx < 0) {
        nack(g, f->seq, f->module, RM_NACK_UNKNOWN_MODULE);
        return;
    }
    if (delivered(g, f->module, f->seq)) {
        g->mod[idx].st.duplicates++;
        ack(g, f->seq, f->module, 0);   /* the PC resent after losing our ACK */
        return;
    }
    for (uint8_t k = 0; k < g->q_len; k++) {
        const rm_gw_cmd_t *q = &g->queue[(g->q_head + k) % RM_GW_WINDOW];
        if (q->module == f->module && q->seq == f->seq)
            return;                     /* already waiting for the radio: its outcome answers both */
    }
    if (g->q_len >= RM_GW_WINDOW) {
        g->queue_full++;
        nack(g, f->seq, f->module, RM_NACK_QUEUE_FULL);
        return;
    }
    rm_gw_cmd_t *q = &g->queue[(g->q_head + g->q_len) % RM_GW_WINDOW];
    g->q_len++;
    q->type = f->type;
    q->seq = f->seq;
    q->module = f->module;
    q->len = f->len;
    memcpy(q->payload, f->payload, f->len);
}

void rm_gw_rx_byte(rm_gateway_t *g, uint8_t byte, uint32_t now_ms)
{
    rm_frame_t f;
    g->lead = 1;
    if (rm_dec_feed(&g->dec, byte, &f))
        handle(g, &f, now_ms);
}

void rm_gw_tick(rm_gateway_t *g, uint32_t now_ms)
{
    uint8_t p[20];
    g->lead = 1;
    if (due(now_ms, g->next_status_ms)) {
        g->next_status_ms += RM_GW_STATUS_PERIOD_MS;
        if (due(now_ms, g->next_status_ms))
            g->next_status_ms = now_ms + RM_GW_STATUS_PERIOD_MS;   /* fell behind: do not burst */
        g->slots_last_s = g->slots_this_s;
        g->slots_this_s = 0;
        g->status_cursor = 0;
    }
    if (g->status_cursor == 0xFF)
        return;
    /* one status frame per loop, so a radio exchange never waits for all of them */
    if (g->status_cursor == 0) {
        uint32_t util = (uint32_t)g->slots_last_s * 1000u / RM_RADIO_SLOTS_PER_S;
        uint32_t dropped = (uint32_t)rm_dec_dropped(&g->dec) + g->rx_overflow;
        rm_put32(p, now_ms - g->boot_ms);
        rm_put16(p + 4, (uint16_t)(util > 1000 ? 1000 : util));
        rm_put16(p + 6, RM_RADIO_SLOTS_PER_S);
        rm_put16(p + 8, (uint16_t)(dropped > 0xFFFF ? 0xFFFF : dropped));
        p[10] = g->q_len;
        emit(g, RM_GATEWAY_STATUS, own_seq(g), RM_MODULE_GATEWAY, p, 11);
    } else {
        const rm_gw_module_t *m = &g->mod[g->status_cursor - 1];
        rm_put32(p, m->st.sent);
        rm_put32(p + 4, m->st.acked);
        rm_put32(p + 8, m->st.retries);
        rm_put32(p + 12, m->st.lost);
        rm_put32(p + 16, m->st.duplicates);
        emit(g, RM_GATEWAY_STATUS, own_seq(g), m->id, p, 20);
    }
    if (++g->status_cursor > g->n_modules)
        g->status_cursor = 0xFF;
}

int rm_gw_next_radio(rm_gateway_t *g, uint32_t now_ms, rm_radio_job_t *job)
{
    /* the slot budget: RM_RADIO_SLOTS_PER_S per second, at most two slots banked */
    uint32_t dt = now_ms - g->last_ms;
    g->last_ms = now_ms;
    if (dt > 10)
        dt = 10;
    g->credit += dt * RM_RADIO_SLOTS_PER_S;
    if (g->credit > 2000)
        g->credit = 2000;
    if (g->job_busy || g->credit < 1000)
        return 0;
    rm_radio_job_t *j = &g->job;
    if (g->q_len) {
        const rm_gw_cmd_t *q = &g->queue[g->q_head];
        j->module = q->module;
        j->arc = RM_ARC_COMMAND;
        j->is_command = 1;
        j->payload[0] = q->type;
        rm_put16(j->payload + 1, q->seq);
        memcpy(j->payload + 3, q->payload, q->len);
        j->len = (uint8_t)(3 + q->len);
    } else {
        int best = -1;
        for (uint8_t i = 0; i < g->n_modules; i++) {
            const rm_gw_module_t *m = &g->mod[i];
            if (!m->period_ms || !due(now_ms, m->next_due_ms))
                continue;
            if (best < 0 || (int32_t)(m->next_due_ms - g->mod[best].next_due_ms) < 0)
                best = i;       /* earliest due first; ties: the lower index */
        }
        if (best < 0)
            return 0;
        rm_gw_module_t *m = &g->mod[best];
        /* at most one period of debt: an overloaded radio is shared round robin */
        m->next_due_ms += m->period_ms;
        if ((int32_t)(m->next_due_ms - (now_ms - m->period_ms)) < 0)
            m->next_due_ms = now_ms - m->period_ms;
        j->module = m->id;
        j->arc = RM_ARC_POLL;
        j->is_command = 0;
        j->payload[0] = RM_PING;
        rm_put16(j->payload + 1, ++g->poll_seq);
        j->len = 3;
    }
    g->credit -= 1000;
    g->slots_this_s++;
    g->job_busy = 1;
    *job = *j;
    return 1;
}

void rm_gw_radio_done(rm_gateway_t *g, uint32_t now_ms, uint8_t attempts, const uint8_t *ackp,
                      uint8_t ack_len)
{
    (void)now_ms;
    if (!g->job_busy)
        return;
    g->job_busy = 0;
    g->lead = 1;
    const rm_radio_job_t *j = &g->job;
    int idx = rm_gw_module_index(g, j->module);
    if (idx < 0)
        return;
    rm_gw_module_t *m = &g->mod[idx];
    m->st.sent++;
    if (attempts > j->arc + 1u)
        attempts = (uint8_t)(j->arc + 1u);
    m->st.retries += attempts ? attempts - 1u : j->arc;
    if (attempts)
        m->st.acked++;
    else
        m->st.lost++;
    if (j->is_command) {
        uint16_t seq = rm_get16(j->payload + 1);
        g->q_head = (uint8_t)((g->q_head + 1) % RM_GW_WINDOW);
        g->q_len--;
        if (attempts) {
            remember(g, j->module, seq);
            ack(g, seq, j->module, attempts);
        } else {
            nack(g, seq, j->module, RM_NACK_RADIO_LOST);
        }
    }
    if (!attempts || !ack_len)
        return;                 /* an auto-ACK without payload: nothing to relay */
    if (ack_len == RM_TELEMETRY_RADIO && ackp[0] == RM_TELEMETRY
        && rm_payload_ok(RM_TELEMETRY, j->module, ackp + 3, RM_TELEMETRY_BODY))
        emit(g, RM_TELEMETRY, own_seq(g), j->module, ackp + 3, RM_TELEMETRY_BODY);
    else
        g->bad_ack_payloads++;
}
