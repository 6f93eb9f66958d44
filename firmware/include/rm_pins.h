/* Every pin of both boards (Arduino Nano, ATmega328P @ 16 MHz). The wiring table in
 * firmware/README.md is this file in prose; change both together. */
#ifndef RM_PINS_H
#define RM_PINS_H

#include <avr/io.h>

/* nRF24L01+ on the hardware SPI (both boards). SCK D13 = PB5, MISO D12 = PB4, MOSI D11 = PB3,
 * and D10 = PB2 (SS) must stay an output for SPI master mode: it is CSN. */
#define RM_NRF_CSN_DDR  DDRB
#define RM_NRF_CSN_PORT PORTB
#define RM_NRF_CSN_BIT  PB2     /* D10 */
#define RM_NRF_CE_DDR   DDRB
#define RM_NRF_CE_PORT  PORTB
#define RM_NRF_CE_BIT   PB1     /* D9 */
/* IRQ (D2 = PD2) is wired but polled through STATUS; no interrupt is used. */

/* Gateway: D0/D1 = the USB serial (the Nano's USB-UART chip), 1 Mbaud (U2X, UBRR 1: exact). */
#define RM_GW_BAUD_UBRR 1u

/* Module: D0/D1 = the UART to the servo driver board (half-duplex bus servo, 1 Mbaud). */
#define RM_SERVO_UBRR 1u
#define RM_SERVO_ID 1u

/* Module: AS5600 on the hardware I2C, A4 = SDA (PC4), A5 = SCL (PC5), 400 kHz. */
#define RM_AS5600_ADDR 0x36u

/* Module: coil drivers (logic-level MOSFET per electromagnet coil; high = coil on =
 * that edge's magnet released). P0 D3 = PD3, P1 D5 = PD5, P2 D6 = PD6, P3 D7 = PD7. */
#define RM_COIL_DDR  DDRD
#define RM_COIL_PORT PORTD
#define RM_COIL_P0 PD3
#define RM_COIL_P1 PD5
#define RM_COIL_P2 PD6
#define RM_COIL_P3 PD7

/* Module: analog inputs (ADC-only pins of the Nano), AVcc reference (5 V). */
#define RM_ADC_BATTERY 6u       /* A6: pack through 30k/10k: V_pack = 4 x V_pin */
#define RM_BATTERY_DIVIDER 4u
#define RM_ADC_COIL 7u          /* A7: coil supply current, shunt amplifier 500 mV/A */
#define RM_COIL_MV_PER_A 500u

#endif
