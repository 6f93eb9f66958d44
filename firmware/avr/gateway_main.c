/* Gateway firmware (Arduino Nano + nRF24L01+): USB serial <-> radio, docs/protocol.md. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/wdt.h>
#include "hal.h"
#include "rm_pins.h"
#include "rm_gateway.h"

#ifndef RM_GW_DEFAULT_IDS
#define RM_GW_DEFAULT_IDS {1, 2, 3}   /* without an EEPROM configuration */
#endif

static rm_gateway_t gw;

static void serial_write(void *ctx, const uint8_t *p, uint16_t n)
{
    (void)ctx;
    hal_uart_write(p, n);
}

int main(void)
{
    MCUSR = 0;
    wdt_disable();
    hal_time_init();
    hal_uart_init(RM_GW_BAUD_UBRR);
    sei();
    uint16_t ids[RM_GW_MAX_MODULES];
    uint8_t channel = RM_RF_CHANNEL_DEFAULT;
    static char gateway_id[RM_GW_ID_LEN] = RM_GW_DEFAULT_ID;   /* EEPROM v2 overrides it */
    uint8_t n = hal_config(&channel, ids, RM_GW_MAX_MODULES, gateway_id);
    if (n == 0) {
        static const uint16_t dflt[] = RM_GW_DEFAULT_IDS;
        for (n = 0; n < sizeof dflt / sizeof dflt[0] && n < RM_GW_MAX_MODULES; n++)
            ids[n] = dflt[n];
    }
    nrf_init(channel, 0);
    wdt_enable(WDTO_250MS);
    rm_gw_init(&gw, ids, n, gateway_id, 0, hal_millis(), serial_write, 0);   /* session 0: real */
    for (;;) {
        wdt_reset();
        uint32_t now = hal_millis();
        int16_t c;
        while ((c = hal_uart_getc()) >= 0)
            rm_gw_rx_byte(&gw, (uint8_t)c, now);
        gw.rx_overflow = hal_uart_rx_overflows();
        rm_gw_tick(&gw, now);
        rm_radio_job_t job;
        if (rm_gw_next_radio(&gw, now, &job)) {
            uint8_t ack[32], ack_len;
            uint8_t attempts = nrf_exchange(job.module, job.payload, job.len, job.arc, ack, &ack_len);
            rm_gw_radio_done(&gw, hal_millis(), attempts, ack, ack_len);
        }
    }
}
