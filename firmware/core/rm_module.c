/* RhoMorph module logic. */
#include "rm_module.h"
#include <string.h>

uint32_t rm_mod_sizeof(void) { return (uint32_t)sizeof(rm_module_t); }

void rm_mod_init(rm_module_t *m, uint16_t id, uint32_t now_ms)
{
    memset(m, 0, sizeof *m);
    m->id = id;
    m->out.servo_speed = RM_MOD_DEFAULT_SPEED;
    m->out.coils = 0;           /* every coil off: the normally-on magnets hold */
    m->brownout = 1;            /* reported once: the module reset */
    m->last_rx_ms = now_ms;
    m->stall_since_ms = now_ms;
}

static void hold_here(rm_module_t *m)
{
    /* "stop where you are": the target becomes the measured position */
    if (m->have_pos) {
        m->out.servo_target = m->pos_good;
        m->out.servo_valid = 1;
    }
}

void rm_mod_tick(rm_module_t *m, uint32_t now, const rm_mod_inputs_t *in)
{
    m->in = *in;
    if (in->servo_ok) {
        m->pos_good = in->servo_position;
        if (!m->have_pos) {
            m->have_pos = 1;
            m->stall_ref = in->servo_position;
            if (!m->out.servo_valid)
                hold_here(m);   /* after a reset: hold, never move to a stale target */
        }
    }
    uint16_t f = 0;
    if (in->encoder_ok)
        m->raw_good = in->raw_count & 0x0FFFu;
    else
        f |= RM_FLAG_ENCODER;
    /* failsafe: radio silence beyond the timeout holds θ and lets every magnet hold; it never
     * energises a coil (a coil on = that magnet released) */
    if (!m->failsafe && (uint32_t)(now - m->last_rx_ms) > RM_MOD_FAILSAFE_MS) {
        m->failsafe = 1;
        m->failsafes++;
        m->radio_fault = 1;
        hold_here(m);
        m->out.coils = 0;
    }
    /* stall: a target away from the position, and the position not moving */
    int32_t err = m->out.servo_target - m->pos_good;
    int32_t moved = m->pos_good - m->stall_ref;
    if (!m->out.servo_valid || !in->servo_ok || (err <= RM_MOD_STALL_TOL && err >= -RM_MOD_STALL_TOL)
        || moved > RM_MOD_STALL_TOL || moved < -RM_MOD_STALL_TOL) {
        m->stall_ref = m->pos_good;
        m->stall_since_ms = now;
    }
    if ((uint32_t)(now - m->stall_since_ms) > RM_MOD_STALL_MS || (m->out.servo_valid && !in->servo_ok))
        f |= RM_FLAG_SERVO_STALL;
    /* battery, with hysteresis */
    if (in->battery_mv < RM_MOD_LOW_BATTERY_MV)
        m->low_batt = 1;
    else if (in->battery_mv > RM_MOD_LOW_BATTERY_MV + RM_MOD_BATTERY_HYST_MV)
        m->low_batt = 0;
    if (m->low_batt)
        f |= RM_FLAG_LOW_BATTERY;
    /* magnet driver: the coil current must match the coils switched on */
    if (in->coil_ma != RM_COIL_SENSE_NONE) {
        uint8_t on = 0;
        for (uint8_t k = 0; k < 4; k++)
            on = (uint8_t)(on + ((m->out.coils >> k) & 1u));
        int32_t diff = (int32_t)in->coil_ma - (int32_t)on * RM_MOD_COIL_MA;
        int bad = diff > RM_MOD_COIL_TOL_MA || diff < -RM_MOD_COIL_TOL_MA;
        if (bad != m->coil_bad) {
            m->coil_bad = (uint8_t)bad;
            m->coil_bad_since_ms = now;
        }
        if (bad && (uint32_t)(now - m->coil_bad_since_ms) >= RM_MOD_COIL_FAULT_MS)
            f |= RM_FLAG_MAGNET;
    }
    m->flags = f;
}

static int seen(rm_module_t *m, uint16_t seq)
{
    for (uint8_t i = 0; i < m->recent_n; i++)
        if (m->recent[i] == seq)
            return 1;
    return 0;
}

int rm_mod_on_radio(rm_module_t *m, uint32_t now, const uint8_t *p, uint8_t len)
{
    if (len < 3 || len > RM_RADIO_MAX) {
        m->malformed++;
        return -1;
    }
    m->last_rx_ms = now;        /* any payload: the gateway is there */
    m->failsafe = 0;
    if (m->loaded_latched) {    /* the telemetry that reported them has gone out with this ACK */
        m->brownout = 0;
        m->radio_fault = 0;
        m->loaded_latched = 0;
    }
    uint8_t type = p[0];
    uint16_t seq = rm_get16(p + 1);
    const uint8_t *b = p + 3;
    uint8_t n = (uint8_t)(len - 3);
    if (type == RM_PING)
        return n == 0 ? 0 : -1;
    int valid = (type == RM_SERVO_TARGET && n == 6) || (type == RM_SERVO_HOLD && n == 0)
             || (type == RM_MAGNET && rm_payload_ok(RM_MAGNET, m->id, b, n));
    if (!valid) {
        m->malformed++;
        return -1;
    }
    if (seen(m, seq)) {         /* the gateway lost our auto-ACK and sent it again */
        m->duplicates++;
        return 0;
    }
    m->recent[m->recent_next] = seq;
    m->recent_next = (uint8_t)((m->recent_next + 1) % RM_MOD_RECENT_SEQS);
    if (m->recent_n < RM_MOD_RECENT_SEQS)
        m->recent_n++;
    m->last_command_seq = seq;
    m->applied++;
    if (type == RM_SERVO_TARGET) {
        uint16_t speed = rm_get16(b + 4);
        m->out.servo_target = (int32_t)rm_get32(b);
        m->out.servo_speed = speed == 0 ? RM_MOD_DEFAULT_SPEED : speed > RM_MOD_MAX_SPEED ? RM_MOD_MAX_SPEED : speed;
        m->out.servo_valid = 1;
    } else if (type == RM_SERVO_HOLD) {
        hold_here(m);
    } else {
        for (uint8_t k = 0; k < 4; k++) {
            uint8_t a = (uint8_t)((b[0] >> (2 * k)) & 3u);
            if (a == RM_MAG_HOLD)
                m->out.coils &= (uint8_t)~(1u << k);
            else if (a == RM_MAG_RELEASE)
                m->out.coils |= (uint8_t)(1u << k);
        }
    }
    return 1;
}

uint8_t rm_mod_telemetry(rm_module_t *m, uint8_t *buf)
{
    m->sequence++;
    uint16_t flags = m->flags;
    if (m->brownout)
        flags |= RM_FLAG_BROWNOUT;
    if (m->radio_fault)
        flags |= RM_FLAG_RADIO;
    m->loaded_latched = (uint8_t)(m->brownout || m->radio_fault);
    buf[0] = RM_TELEMETRY;
    rm_put16(buf + 1, (uint16_t)m->sequence);
    uint8_t *t = buf + 3;
    rm_put32(t, m->sequence);
    rm_put16(t + 4, m->raw_good);
    rm_put32(t + 6, (uint32_t)m->pos_good);
    rm_put32(t + 10, (uint32_t)(m->out.servo_valid ? m->out.servo_target : m->pos_good));
    t[14] = (uint8_t)(~m->out.coils & 0x0Fu);   /* bit k = 1: P_k holding */
    rm_put16(t + 15, m->in.battery_mv);
    rm_put16(t + 17, flags);
    rm_put16(t + 19, m->last_command_seq);
    return RM_TELEMETRY_RADIO;
}
