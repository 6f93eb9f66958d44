/* The AVR hardware layer shared by the gateway and the module: 1 ms tick, UART rings,
 * SPI + a register-level nRF24L01+ driver, I2C, ADC, EEPROM configuration. */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/eeprom.h>
#include <util/atomic.h>
#include <util/delay.h>
#include <string.h>
#include "hal.h"
#include "rm_proto.h"
#include "rm_pins.h"


/* ---------------------------------------------------------------- time: Timer0 CTC, 1 kHz */
static volatile uint32_t ms;
ISR(TIMER0_COMPA_vect) { ms++; }

void hal_time_init(void)
{
    TCCR0A = (1 << WGM01);                  /* CTC */
    TCCR0B = (1 << CS01) | (1 << CS00);     /* /64: 250 kHz */
    OCR0A = 249;                            /* 1 ms */
    TIMSK0 = (1 << OCIE0A);
}

uint32_t hal_millis(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = ms; }
    return t;
}

void hal_delay_us(uint16_t us)
{
    while (us--)
        _delay_us(1);
}

/* ---------------------------------------------------------------- UART0, interrupt-driven */
#define RX_RING 64u   /* docs/protocol.md §1: the PC's window keeps within it */
#define TX_RING 64u
static volatile uint8_t rx_buf[RX_RING], tx_buf[TX_RING];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;
static volatile uint16_t rx_over;

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) % RX_RING);
    if (next == rx_tail) {
        rx_over++;
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1) % TX_RING);
}

void hal_uart_init(uint8_t ubrr)
{
    UCSR0A = (1 << U2X0);
    UBRR0H = 0;
    UBRR0L = ubrr;
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);     /* 8N1 */
    UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
}

int16_t hal_uart_getc(void)
{
    if (rx_head == rx_tail)
        return -1;
    uint8_t c = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1) % RX_RING);
    return c;
}

void hal_uart_flush_rx(void)
{
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { rx_tail = rx_head; }
}

void hal_uart_write(const uint8_t *p, uint16_t n)
{
    while (n--) {
        uint8_t next = (uint8_t)((tx_head + 1) % TX_RING);
        while (next == tx_tail)
            ;                                   /* the ISR drains it: 10 µs per byte */
        tx_buf[tx_head] = *p++;
        tx_head = next;
        UCSR0B |= (1 << UDRIE0);
    }
}

uint16_t hal_uart_rx_overflows(void)
{
    uint16_t v;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = rx_over; }
    return v;
}

/* ---------------------------------------------------------------- SPI + nRF24L01+ */
enum {
    NRF_CONFIG = 0x00, NRF_EN_AA = 0x01, NRF_EN_RXADDR = 0x02, NRF_SETUP_AW = 0x03,
    NRF_SETUP_RETR = 0x04, NRF_RF_CH = 0x05, NRF_RF_SETUP = 0x06, NRF_STATUS = 0x07,
    NRF_OBSERVE_TX = 0x08, NRF_RX_ADDR_P0 = 0x0A, NRF_RX_ADDR_P1 = 0x0B, NRF_TX_ADDR = 0x10,
    NRF_FIFO_STATUS = 0x17, NRF_DYNPD = 0x1C, NRF_FEATURE = 0x1D,
    NRF_R_RX_PL_WID = 0x60, NRF_R_RX_PAYLOAD = 0x61, NRF_W_TX_PAYLOAD = 0xA0,
    NRF_W_ACK_PAYLOAD = 0xA8, NRF_FLUSH_TX = 0xE1, NRF_FLUSH_RX = 0xE2, NRF_NOP = 0xFF,
    RX_DR = 0x40, TX_DS = 0x20, MAX_RT = 0x10
};

static uint8_t spi(uint8_t b)
{
    SPDR = b;
    while (!(SPSR & (1 << SPIF)))
        ;
    return SPDR;
}

#define CSN_LOW() (RM_NRF_CSN_PORT &= (uint8_t)~(1 << RM_NRF_CSN_BIT))
#define CSN_HIGH() (RM_NRF_CSN_PORT |= (1 << RM_NRF_CSN_BIT))
#define CE_LOW() (RM_NRF_CE_PORT &= (uint8_t)~(1 << RM_NRF_CE_BIT))
#define CE_HIGH() (RM_NRF_CE_PORT |= (1 << RM_NRF_CE_BIT))

static uint8_t cmd(uint8_t c, const uint8_t *out, uint8_t *in, uint8_t n)
{
    CSN_LOW();
    uint8_t status = spi(c);
    for (uint8_t i = 0; i < n; i++) {
        uint8_t v = spi(out ? out[i] : NRF_NOP);
        if (in)
            in[i] = v;
    }
    CSN_HIGH();
    return status;
}

static void wreg(uint8_t reg, uint8_t v) { cmd((uint8_t)(0x20 | reg), &v, 0, 1); }
static uint8_t rreg(uint8_t reg) { uint8_t v; cmd(reg, 0, &v, 1); return v; }

void nrf_address(uint16_t module, uint8_t a[5])
{
    a[0] = 0x52; a[1] = 0x4D; a[2] = 0x00;       /* "RM", 0, then the id, little endian */
    a[3] = (uint8_t)module; a[4] = (uint8_t)(module >> 8);
}

void nrf_init(uint8_t channel, uint8_t prim_rx)
{
    RM_NRF_CSN_DDR |= (1 << RM_NRF_CSN_BIT);
    RM_NRF_CE_DDR |= (1 << RM_NRF_CE_BIT);
    DDRB |= (1 << PB3) | (1 << PB5);            /* MOSI, SCK */
    CSN_HIGH();
    CE_LOW();
    SPCR = (1 << SPE) | (1 << MSTR);            /* mode 0, f/4 = 4 MHz ... */
    SPSR = (1 << SPI2X);                        /* ... x2 = 8 MHz (nRF24: 10 MHz max) */
    _delay_ms(5);                               /* power-on reset of the radio */
    wreg(NRF_SETUP_AW, 0x03);                   /* 5-byte addresses */
    wreg(NRF_RF_CH, channel & 0x7F);
    wreg(NRF_RF_SETUP, 0x06);                   /* 1 Mbps, 0 dBm */
    wreg(NRF_EN_AA, 0x3F);                      /* auto-ACK on every pipe */
    wreg(NRF_SETUP_RETR, (1 << 4) | 5);         /* 500 µs, 5 retries (rewritten per exchange) */
    wreg(NRF_FEATURE, 0x06);                    /* EN_DPL, EN_ACK_PAY */
    wreg(NRF_DYNPD, 0x3F);
    wreg(NRF_EN_RXADDR, prim_rx ? 0x02 : 0x01); /* module: pipe 1; gateway: pipe 0 (the ACKs) */
    cmd(NRF_FLUSH_TX, 0, 0, 0);
    cmd(NRF_FLUSH_RX, 0, 0, 0);
    wreg(NRF_STATUS, RX_DR | TX_DS | MAX_RT);
    /* 16-bit CRC, powered up, interrupts masked (polled) */
    wreg(NRF_CONFIG, (uint8_t)(0x70 | 0x08 | 0x04 | 0x02 | (prim_rx ? 1 : 0)));
    _delay_ms(2);                               /* power-up to standby */
}

uint8_t nrf_exchange(uint16_t module, const uint8_t *p, uint8_t len, uint8_t arc,
                     uint8_t *ack, uint8_t *ack_len)
{
    uint8_t a[5];
    nrf_address(module, a);
    *ack_len = 0;
    CE_LOW();
    cmd(0x20 | NRF_TX_ADDR, a, 0, 5);
    cmd(0x20 | NRF_RX_ADDR_P0, a, 0, 5);        /* the auto-ACK comes back on pipe 0 */
    wreg(NRF_SETUP_RETR, (uint8_t)((1 << 4) | (arc & 0x0F)));
    cmd(NRF_FLUSH_TX, 0, 0, 0);
    wreg(NRF_STATUS, RX_DR | TX_DS | MAX_RT);
    cmd(NRF_W_TX_PAYLOAD, p, 0, len);
    CE_HIGH();
    _delay_us(15);
    CE_LOW();
    uint8_t status;
    uint32_t t0 = hal_millis();
    do {                                        /* (arc + 1) x (500 µs + airtime) < 5 ms */
        status = cmd(NRF_NOP, 0, 0, 0);
    } while (!(status & (TX_DS | MAX_RT)) && hal_millis() - t0 < 10);
    uint8_t attempts = 0;
    if (status & TX_DS) {
        attempts = (uint8_t)((rreg(NRF_OBSERVE_TX) & 0x0F) + 1);
        if ((status & RX_DR) || !(rreg(NRF_FIFO_STATUS) & 0x01)) {
            uint8_t w;
            cmd(NRF_R_RX_PL_WID, 0, &w, 1);
            if (w > 32) {
                cmd(NRF_FLUSH_RX, 0, 0, 0);     /* corrupt width: the datasheet says flush */
            } else {
                cmd(NRF_R_RX_PAYLOAD, 0, ack, w);
                *ack_len = w;
            }
        }
    } else {
        cmd(NRF_FLUSH_TX, 0, 0, 0);             /* MAX_RT (or no radio): lost */
    }
    cmd(NRF_FLUSH_RX, 0, 0, 0);
    wreg(NRF_STATUS, RX_DR | TX_DS | MAX_RT);
    return attempts;
}

void nrf_listen(uint16_t module)
{
    uint8_t a[5];
    nrf_address(module, a);
    cmd(0x20 | NRF_RX_ADDR_P1, a, 0, 5);
    CE_HIGH();
}

uint8_t nrf_receive(uint8_t *p)
{
    if (rreg(NRF_FIFO_STATUS) & 0x01)           /* RX_EMPTY */
        return 0;
    uint8_t w;
    cmd(NRF_R_RX_PL_WID, 0, &w, 1);
    if (w == 0 || w > 32) {
        cmd(NRF_FLUSH_RX, 0, 0, 0);
        wreg(NRF_STATUS, RX_DR);
        return 0;
    }
    cmd(NRF_R_RX_PAYLOAD, 0, p, w);
    wreg(NRF_STATUS, RX_DR);
    return w;
}

void nrf_load_ack(const uint8_t *p, uint8_t len)
{
    /* the auto-ACK of the payload just received (130 µs turnaround + ~300 µs with a 24-byte
     * payload) must be out before the TX FIFO is replaced */
    _delay_us(500);
    cmd(NRF_FLUSH_TX, 0, 0, 0);
    cmd(NRF_W_ACK_PAYLOAD | 1, p, 0, len);      /* pipe 1 */
    wreg(NRF_STATUS, TX_DS | MAX_RT);
}

/* ---------------------------------------------------------------- I2C */
#define TWI_WAIT() do { uint16_t _n = 2000; while (!(TWCR & (1 << TWINT))) if (!--_n) goto fail; } while (0)

void twi_init(void)
{
    TWSR = 0;
    TWBR = 12;                                  /* 16 MHz / (16 + 2 x 12) = 400 kHz */
    TWCR = (1 << TWEN);
}

int8_t twi_read(uint8_t addr, uint8_t reg, uint8_t *p, uint8_t n)
{
    TWCR = (1 << TWINT) | (1 << TWSTA) | (1 << TWEN);
    TWI_WAIT();
    TWDR = (uint8_t)(addr << 1);
    TWCR = (1 << TWINT) | (1 << TWEN);
    TWI_WAIT();
    if ((TWSR & 0xF8) != 0x18)                  /* SLA+W not acknowledged: no encoder */
        goto fail;
    TWDR = reg;
    TWCR = (1 << TWINT) | (1 << TWEN);
    TWI_WAIT();
    TWCR = (1 << TWINT) | (1 << TWSTA) | (1 << TWEN);
    TWI_WAIT();
    TWDR = (uint8_t)((addr << 1) | 1);
    TWCR = (1 << TWINT) | (1 << TWEN);
    TWI_WAIT();
    if ((TWSR & 0xF8) != 0x40)
        goto fail;
    for (uint8_t i = 0; i < n; i++) {
        TWCR = (uint8_t)((1 << TWINT) | (1 << TWEN) | (i + 1 < n ? (1 << TWEA) : 0));
        TWI_WAIT();
        p[i] = TWDR;
    }
    TWCR = (1 << TWINT) | (1 << TWSTO) | (1 << TWEN);
    return 0;
fail:
    TWCR = (1 << TWINT) | (1 << TWSTO) | (1 << TWEN);
    return -1;
}

/* ---------------------------------------------------------------- ADC */
uint16_t hal_adc_mv(uint8_t channel)
{
    ADMUX = (uint8_t)((1 << REFS0) | (channel & 0x0F));  /* AVcc reference */
    ADCSRA = (1 << ADEN) | (1 << ADSC) | (1 << ADPS2) | (1 << ADPS1) | (1 << ADPS0);
    while (ADCSRA & (1 << ADSC))
        ;
    return (uint16_t)(((uint32_t)ADC * 5000u) / 1023u);
}

/* ---------------------------------------------------------------- EEPROM configuration */
uint8_t hal_config(uint8_t *channel, uint16_t *ids, uint8_t max_ids, char *gateway_id)
{
    /* 'R' 'M' version (1 or 2) channel n ids[n] (u16 LE), then in version 2 the gateway id
     * (16 bytes, NUL padded; firmware/README.md); anything else: not configured */
    uint8_t version = eeprom_read_byte((const uint8_t *)2);
    if (eeprom_read_byte((const uint8_t *)0) != 'R' || eeprom_read_byte((const uint8_t *)1) != 'M'
        || (version != 1 && version != 2))
        return 0;
    *channel = eeprom_read_byte((const uint8_t *)3);
    uint8_t stored = eeprom_read_byte((const uint8_t *)4);
    uint8_t n = stored > max_ids ? max_ids : stored;
    for (uint8_t i = 0; i < n; i++)
        ids[i] = eeprom_read_word((const uint16_t *)(uintptr_t)(5 + 2 * i));
    if (gateway_id && version == 2)
        eeprom_read_block(gateway_id, (const void *)(uintptr_t)(5 + 2 * stored), RM_GW_ID_LEN);
    return n;
}
