/* Accessors for the host shared library (tests and the radio bridge drive the core through
 * ctypes and read its state here, so Python never mirrors the C structs' layout). */
#include "rm_gateway.h"
#include "rm_module.h"

#define GET(type, name, expr) type name(const void *p) { return (expr); }

GET(uint8_t, rm_mod_get_servo_valid, ((const rm_module_t *)p)->out.servo_valid)
GET(int32_t, rm_mod_get_servo_target, ((const rm_module_t *)p)->out.servo_target)
GET(uint16_t, rm_mod_get_servo_speed, ((const rm_module_t *)p)->out.servo_speed)
GET(uint8_t, rm_mod_get_coils, ((const rm_module_t *)p)->out.coils)
GET(uint8_t, rm_mod_get_failsafe, ((const rm_module_t *)p)->failsafe)
GET(uint16_t, rm_mod_get_flags, ((const rm_module_t *)p)->flags)
GET(uint16_t, rm_mod_get_duplicates, ((const rm_module_t *)p)->duplicates)
GET(uint16_t, rm_mod_get_applied, ((const rm_module_t *)p)->applied)
GET(uint16_t, rm_mod_get_malformed, ((const rm_module_t *)p)->malformed)
GET(uint16_t, rm_mod_get_last_command_seq, ((const rm_module_t *)p)->last_command_seq)

void rm_mod_set_inputs(void *p, uint32_t now_ms, uint8_t encoder_ok, uint16_t raw, uint8_t servo_ok,
                       int32_t servo_position, uint16_t battery_mv, uint16_t coil_ma)
{
    rm_mod_inputs_t in = {encoder_ok, raw, servo_ok, servo_position, battery_mv, coil_ma};
    rm_mod_tick((rm_module_t *)p, now_ms, &in);
}

GET(uint8_t, rm_gw_get_queue_len, ((const rm_gateway_t *)p)->q_len)
GET(uint16_t, rm_gw_get_dropped, rm_dec_dropped(&((const rm_gateway_t *)p)->dec))
GET(uint16_t, rm_gw_get_bad_ack_payloads, ((const rm_gateway_t *)p)->bad_ack_payloads)

/* per-module radio counters: which 0 sent, 1 acked, 2 retries, 3 lost, 4 duplicates */
uint32_t rm_gw_get_stat(const void *p, uint16_t module, uint8_t which)
{
    const rm_gateway_t *g = p;
    int i = rm_gw_module_index(g, module);
    if (i < 0 || which > 4)
        return 0xFFFFFFFFu;
    const uint32_t *s = &g->mod[i].st.sent;
    return s[which];
}

uint16_t rm_gw_get_period(const void *p, uint16_t module)
{
    const rm_gateway_t *g = p;
    int i = rm_gw_module_index(g, module);
    return i < 0 ? 0xFFFFu : g->mod[i].period_ms;
}

/* decoder statistics, in the order of rm_dec_stats_t */
uint16_t rm_dec_get_stat(const void *p, uint8_t which)
{
    const uint16_t *s = &((const rm_decoder_t *)p)->stats.frames;
    return which < 8 ? s[which] : 0xFFFFu;
}
uint32_t rm_dec_sizeof(void) { return (uint32_t)sizeof(rm_decoder_t); }
uint32_t rm_frame_sizeof(void) { return (uint32_t)sizeof(rm_frame_t); }
