/* Module firmware (Arduino Nano + nRF24L01+ + AS5600 + bus servo driver + 4 coils). */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include "hal.h"
#include "rm_pins.h"
#include "rm_module.h"

#ifndef RM_MODULE_ID
#define RM_MODULE_ID 1                /* without an EEPROM configuration */
#endif
#define SENSE_PERIOD_MS 5
#define SERVO_REFRESH_MS 100

static rm_module_t mod;

/* ---------------------------------------------------------------- bus servo (Feetech STS
 * protocol on the UART through the servo driver board, multi-turn mode: positions are
 * sign-magnitude 16 bit, +-30719 counts) */
#define STS_POS_LIMIT 30719
static uint8_t sts_sum(const uint8_t *p, uint8_t n)
{
    uint8_t s = 0;
    for (uint8_t i = 2; i < n; i++)
        s = (uint8_t)(s + p[i]);
    return (uint8_t)~s;
}

static void sts_write_goal(int32_t pos, uint16_t speed)
{
    if (pos > STS_POS_LIMIT) pos = STS_POS_LIMIT;
    if (pos < -STS_POS_LIMIT) pos = -STS_POS_LIMIT;
    uint16_t v = pos < 0 ? (uint16_t)(0x8000u | (uint16_t)(-pos)) : (uint16_t)pos;
    if (speed > 0x7FFF) speed = 0x7FFF;
    uint8_t p[13] = {0xFF, 0xFF, RM_SERVO_ID, 9, 0x03, 0x2A,
                     (uint8_t)v, (uint8_t)(v >> 8), 0, 0, (uint8_t)speed, (uint8_t)(speed >> 8), 0};
    p[12] = sts_sum(p, 12);
    hal_uart_flush_rx();
    hal_uart_write(p, 13);
}

static uint8_t sts_read_position(int32_t *pos)
{
    uint8_t p[8] = {0xFF, 0xFF, RM_SERVO_ID, 4, 0x02, 0x38, 2, 0};
    p[7] = sts_sum(p, 7);
    hal_uart_flush_rx();
    hal_uart_write(p, 8);
    uint8_t r[8], n = 0;
    uint32_t t0 = hal_millis();
    while (n < 8 && hal_millis() - t0 < 3) {      /* FF FF id 4 err lo hi sum */
        int16_t c = hal_uart_getc();
        if (c < 0)
            continue;
        r[n++] = (uint8_t)c;
        if ((n == 1 || n == 2) && r[n - 1] != 0xFF)
            n = 0;
    }
    if (n < 8 || r[2] != RM_SERVO_ID || r[3] != 4 || sts_sum(r, 7) != r[7])
        return 0;
    uint16_t v = (uint16_t)(r[5] | (r[6] << 8));
    *pos = (v & 0x8000u) ? -(int32_t)(v & 0x7FFFu) : (int32_t)v;
    return 1;
}

/* ---------------------------------------------------------------- coils */
static void coils_out(uint8_t coils)
{
    uint8_t v = RM_COIL_PORT & (uint8_t)~((1 << RM_COIL_P0) | (1 << RM_COIL_P1) | (1 << RM_COIL_P2) | (1 << RM_COIL_P3));
    if (coils & 1) v |= (1 << RM_COIL_P0);
    if (coils & 2) v |= (1 << RM_COIL_P1);
    if (coils & 4) v |= (1 << RM_COIL_P2);
    if (coils & 8) v |= (1 << RM_COIL_P3);
    RM_COIL_PORT = v;
}

static void sense(rm_mod_inputs_t *in)
{
    uint8_t b[2];
    /* AS5600: STATUS (0x0B) bit 5 = magnet detected; RAW ANGLE (0x0C, 0x0D) */
    in->encoder_ok = twi_read(RM_AS5600_ADDR, 0x0B, b, 1) == 0 && (b[0] & 0x20);
    if (in->encoder_ok && twi_read(RM_AS5600_ADDR, 0x0C, b, 2) == 0)
        in->raw_count = (uint16_t)(((b[0] & 0x0F) << 8) | b[1]);
    else
        in->encoder_ok = 0;
    in->servo_ok = sts_read_position(&in->servo_position);
    in->battery_mv = (uint16_t)(hal_adc_mv(RM_ADC_BATTERY) * RM_BATTERY_DIVIDER);
    in->coil_ma = (uint16_t)((uint32_t)hal_adc_mv(RM_ADC_COIL) * 1000u / RM_COIL_MV_PER_A);
}

int main(void)
{
    MCUSR = 0;
    wdt_disable();
    RM_COIL_DDR |= (1 << RM_COIL_P0) | (1 << RM_COIL_P1) | (1 << RM_COIL_P2) | (1 << RM_COIL_P3);
    coils_out(0);                               /* first of all: every magnet holds */
    hal_time_init();
    hal_uart_init(RM_SERVO_UBRR);
    twi_init();
    sei();
    uint16_t id = RM_MODULE_ID;
    uint8_t channel = RM_RF_CHANNEL_DEFAULT;
    hal_config(&channel, &id, 1, 0);
    nrf_init(channel, 1);
    wdt_enable(WDTO_250MS);
    uint32_t now = hal_millis();
    rm_mod_init(&mod, id, now);
    rm_mod_inputs_t in;
    sense(&in);
    rm_mod_tick(&mod, now, &in);
    uint8_t tel[RM_TELEMETRY_RADIO], rx[32];
    nrf_load_ack(tel, rm_mod_telemetry(&mod, tel));
    nrf_listen(id);
    rm_mod_outputs_t sent = {0, 0, 0, 0};
    uint32_t last_sense = now, last_servo = now;
    for (;;) {
        wdt_reset();
        now = hal_millis();
        uint8_t n = nrf_receive(rx);
        if (n) {
            rm_mod_on_radio(&mod, now, rx, n);
            nrf_load_ack(tel, rm_mod_telemetry(&mod, tel));
        }
        if (now - last_sense >= SENSE_PERIOD_MS) {
            last_sense = now;
            sense(&in);
            rm_mod_tick(&mod, now, &in);
        }
        const rm_mod_outputs_t *o = &mod.out;
        coils_out(o->coils);
        if (o->servo_valid && (o->servo_target != sent.servo_target || o->servo_speed != sent.servo_speed
                               || !sent.servo_valid || now - last_servo >= SERVO_REFRESH_MS)) {
            sts_write_goal(o->servo_target, o->servo_speed);
            sent = *o;
            last_servo = now;
        }
    }
}
