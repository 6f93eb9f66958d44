/* The thin AVR hardware layer of both firmwares (ATmega328P @ 16 MHz). */
#ifndef RM_HAL_H
#define RM_HAL_H

#include <stdint.h>

void hal_time_init(void);
uint32_t hal_millis(void);
void hal_delay_us(uint16_t us);

/* UART0 with interrupt-driven rings (RX 64 bytes, as docs/protocol.md §1 assumes) */
void hal_uart_init(uint8_t ubrr_u2x);
int16_t hal_uart_getc(void);            /* -1 when empty */
void hal_uart_write(const uint8_t *p, uint16_t n);   /* blocks while the TX ring is full */
uint16_t hal_uart_rx_overflows(void);
void hal_uart_flush_rx(void);

/* nRF24L01+ (register level) */
void nrf_init(uint8_t channel, uint8_t prim_rx);
void nrf_address(uint16_t module, uint8_t addr[5]);
/* gateway: one exchange with auto-retransmit `arc`; returns attempts (0 = lost) and the
 * ACK payload (if any) in ack / *ack_len. */
uint8_t nrf_exchange(uint16_t module, const uint8_t *p, uint8_t len, uint8_t arc,
                     uint8_t *ack, uint8_t *ack_len);
/* module: listen on pipe 1 at our address */
void nrf_listen(uint16_t module);
uint8_t nrf_receive(uint8_t *p);        /* payload length, 0 if none */
void nrf_load_ack(const uint8_t *p, uint8_t len);

/* I2C (TWI) */
void twi_init(void);
int8_t twi_read(uint8_t addr, uint8_t reg, uint8_t *p, uint8_t n);   /* 0 ok, -1 bus error */

/* ADC */
uint16_t hal_adc_mv(uint8_t channel);

/* EEPROM configuration (layout in firmware/README.md) */
uint8_t hal_config(uint8_t *channel, uint16_t *ids, uint8_t max_ids, char *gateway_id);

#endif
