/* The gateway's AVR binary itself (build/avr/gateway.elf) in simavr: UART0 on a pty (simavr's
 * uart_pty part), the nRF24L01+ replaced by a register-level stub on the SPI bus that answers
 * every transmission to a served module with an auto-ACK carrying a TELEMETRY payload (it
 * echoes the last command the module got), and lets transmissions to other modules run out
 * of retransmissions (MAX_RT).
 *
 *   simavr_gateway build/avr/gateway.elf --modules 1,2,3 [--ports-file F --name gw0]
 *                  [--eeprom HEXBYTES]   (the EEPROM contents, e.g. from tools/eeprom_image.py)
 *
 * Prints "RADIO module N payload HEX" for every transmission. Paced to real time. */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include "sim_avr.h"
#include "sim_elf.h"
#include "avr_spi.h"
#include "avr_ioport.h"
#include "avr_eeprom.h"
#include "uart_pty.h"

static avr_t *avr;
static uart_pty_t uart;
static volatile sig_atomic_t stop;
static void on_stop(int s) { (void)s; stop = 1; }

/* ---------------------------------------------------------------- nRF24L01+ stub */
static uint8_t regs[32], tx_addr[5], rx_p0[5], rx_p1[5];
static uint8_t txp[32], txn, rxp[32], rxn, status_ = 0x0E;
static uint8_t cmd, idx, in_tx;
static uint16_t served[32];
static int n_served;
static struct { uint32_t seq; int32_t target; uint16_t last_cmd; uint8_t coils; } mod[32];

static int served_index(uint16_t id)
{
    for (int i = 0; i < n_served; i++)
        if (served[i] == id)
            return i;
    return -1;
}

static uint8_t *addr_reg(uint8_t r)
{
    return r == 0x10 ? tx_addr : r == 0x0A ? rx_p0 : r == 0x0B ? rx_p1 : NULL;
}

static void put32(uint8_t *p, uint32_t v) { for (int k = 0; k < 4; k++) p[k] = (uint8_t)(v >> (8 * k)); }

static void transmit(void)
{
    uint16_t id = (uint16_t)(tx_addr[3] | tx_addr[4] << 8);
    printf("RADIO channel %u module %u payload ", regs[0x05], id);
    for (int i = 0; i < txn; i++)
        printf("%02X", txp[i]);
    printf("\n");
    fflush(stdout);
    int i = served_index(id);
    uint8_t arc = regs[0x04] & 0x0F;
    if (i < 0 || tx_addr[0] != 0x52 || tx_addr[1] != 0x4D || memcmp(tx_addr, rx_p0, 5) != 0) {
        status_ |= 0x10;                        /* MAX_RT */
        regs[0x08] = arc;                       /* OBSERVE_TX.ARC_CNT */
        return;
    }
    if (txn >= 3 && txp[0] == 0x10 && txn == 9) {
        mod[i].target = (int32_t)(txp[3] | txp[4] << 8 | txp[5] << 16 | (uint32_t)txp[6] << 24);
        mod[i].last_cmd = (uint16_t)(txp[1] | txp[2] << 8);
    } else if (txn >= 3 && (txp[0] == 0x11 || txp[0] == 0x13)) {
        mod[i].last_cmd = (uint16_t)(txp[1] | txp[2] << 8);
    }
    uint8_t *t = rxp + 3;
    mod[i].seq++;
    rxp[0] = 0x20;
    rxp[1] = (uint8_t)mod[i].seq;
    rxp[2] = (uint8_t)(mod[i].seq >> 8);
    put32(t, mod[i].seq);
    t[4] = (uint8_t)(1000 + id); t[5] = (uint8_t)((1000 + id) >> 8);   /* raw count */
    put32(t + 6, (uint32_t)mod[i].target);
    put32(t + 10, (uint32_t)mod[i].target);
    t[14] = 0x0F;
    t[15] = 12000 & 0xFF; t[16] = 12000 >> 8;
    t[17] = 0; t[18] = 0;
    t[19] = (uint8_t)mod[i].last_cmd; t[20] = (uint8_t)(mod[i].last_cmd >> 8);
    rxn = 24;
    status_ |= 0x20 | 0x40;                     /* TX_DS, RX_DR (the ACK payload) */
    regs[0x08] = 0;
}

static void csn_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    if (value) {                                /* CSN high: end of a command */
        if (cmd == 0x61)
            rxn = 0;                            /* the ACK payload was read */
        in_tx = 0;
    } else {
        in_tx = 1;
        idx = 0;
    }
}

static uint8_t fifo_status(void) { return (uint8_t)((rxn == 0 ? 0x01 : 0) | (txn == 0 ? 0x10 : 0)); }

static void ce_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    if (value && !(regs[0x00] & 1) && txn) {    /* CE pulse in PTX mode with a payload */
        transmit();
        txn = 0;
    }
}

static void spi_hook(struct avr_irq_t *irq, uint32_t b, void *param)
{
    (void)irq; (void)param;
    uint8_t reply = 0xFF;
    if (!in_tx)
        return;
    if (idx == 0) {
        cmd = (uint8_t)b;
        reply = status_;
        if (cmd == 0xE1) txn = 0;               /* FLUSH_TX */
        if (cmd == 0xE2) { rxn = 0; status_ &= (uint8_t)~0x40; }  /* FLUSH_RX */
        if (cmd == 0xA0) txn = 0;
    } else {
        uint8_t k = (uint8_t)(idx - 1);
        if (cmd < 0x20) {                       /* R_REGISTER */
            uint8_t r = cmd & 0x1F, *a = addr_reg(r);
            reply = a ? a[k % 5] : r == 0x07 ? status_ : r == 0x17 ? fifo_status() : regs[r];
        } else if (cmd < 0x40) {                /* W_REGISTER */
            uint8_t r = cmd & 0x1F, *a = addr_reg(r);
            if (a)
                a[k % 5] = (uint8_t)b;
            else if (r == 0x07)
                status_ &= (uint8_t)~(b & 0x70);
            else
                regs[r] = (uint8_t)b;
        } else if (cmd == 0xA0) {
            if (txn < 32) txp[txn++] = (uint8_t)b;
        } else if (cmd == 0x60) {
            reply = rxn;
        } else if (cmd == 0x61) {
            reply = k < rxn ? rxp[k] : 0;
        }
    }
    idx++;
    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_INPUT), reply);
}

static double wall(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: simavr_gateway gateway.elf --modules 1,2,3 [--ports-file F --name gw0]\n");
        return 2;
    }
    const char *ports_file = NULL, *name = "gw0", *eeprom = NULL;
    for (int i = 2; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--modules")) {
            for (char *s = argv[i + 1]; *s && n_served < 32;) {
                char *end;
                served[n_served++] = (uint16_t)strtol(s, &end, 10);
                s = *end == ',' ? end + 1 : end;
            }
        } else if (!strcmp(argv[i], "--ports-file")) {
            ports_file = argv[i + 1];
        } else if (!strcmp(argv[i], "--name")) {
            name = argv[i + 1];
        } else if (!strcmp(argv[i], "--eeprom")) {
            eeprom = argv[i + 1];
        }
    }
    elf_firmware_t f;
    memset(&f, 0, sizeof f);
    if (elf_read_firmware(argv[1], &f) != 0) {
        fprintf(stderr, "simavr_gateway: cannot read %s\n", argv[1]);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "simavr_gateway: no atmega328p core\n");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &f);
    avr->frequency = 16000000;
    avr->log = 1;
    if (eeprom) {
        static uint8_t ee[1024];
        size_t n = strlen(eeprom) / 2;
        for (size_t k = 0; k < n && k < sizeof ee; k++) {
            unsigned v;
            sscanf(eeprom + 2 * k, "%2x", &v);
            ee[k] = (uint8_t)v;
        }
        avr_eeprom_desc_t d = {ee, 0, (uint32_t)n};
        avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &d);
    }
    uart_pty_init(avr, &uart);
    uart_pty_connect(&uart, '0');
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT), spi_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 2), csn_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1), ce_hook, NULL);
    signal(SIGINT, on_stop);
    signal(SIGTERM, on_stop);
    if (ports_file) {
        char tmp[512];
        snprintf(tmp, sizeof tmp, "%s.tmp", ports_file);
        FILE *pf = fopen(tmp, "w");
        if (!pf || fprintf(pf, "{\"%s\": \"%s\"}\n", name, uart.pty.slavename) < 0 || fclose(pf) != 0
            || rename(tmp, ports_file) != 0) {
            perror("simavr_gateway: ports file");
            return 1;
        }
    }
    printf("simavr_gateway: %s on %s\n", argv[1], uart.pty.slavename);
    fflush(stdout);
    double t0 = wall();
    int state = cpu_Running;
    while (!stop && state != cpu_Done && state != cpu_Crashed) {
        state = avr_run(avr);
        if ((avr->cycle & 0x3FFF) < 8) {        /* pace to real time: never ahead of the wall clock */
            double ahead = (double)avr->cycle / 16e6 - (wall() - t0);
            if (ahead > 0.002)
                usleep((useconds_t)(ahead * 1e6));
        }
    }
    printf("simavr_gateway: stopped (%s) after %.2f s of AVR time\n",
           state == cpu_Crashed ? "CRASHED" : state == cpu_Done ? "done" : "running", (double)avr->cycle / 16e6);
    fflush(stdout);
    /* no uart_pty_stop(): its thread may sit in select() on a pty the PC closed; exiting ends it */
    _exit(state == cpu_Crashed ? 1 : 0);
}
