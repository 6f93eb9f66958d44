/* Host build of the gateway firmware: the same core (core/rm_gateway.c) behind a host
 * hardware layer. Serial = a pty the PC opens like /dev/ttyUSB0 (opening it "resets" the
 * gateway, as DTR resets a Nano, and it sends HELLO); radio = a TCP connection to a radio
 * bridge that carries each exchange to a module (firmware/host/radio_bridge.py).
 *
 *   gateway_host --modules 1,2,3 --radio 127.0.0.1:PORT [--ports-file F --name gw0]
 *                [--id GATEWAY_ID (default: the name; "" = no identity block, as older
 *                 firmware)] [--session N (HELLO's session token, default 0 as on real hardware)]
 *
 * Radio exchange on the TCP stream: gateway -> bridge  n:u8 module:u16 arc:u8 payload[n-3]
 *                                   bridge -> gateway  n:u8 attempts:u8 ack_payload[n-1]
 * SIGUSR1 resets the gateway (a brown-out); SIGINT/SIGTERM end it. */
#include <errno.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>
#include "rm_gateway.h"

static volatile sig_atomic_t stop, reset_req;
static void on_stop(int s) { (void)s; stop = 1; }
static void on_reset(int s) { (void)s; reset_req = 1; }

static uint32_t millis(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (uint32_t)((uint64_t)t.tv_sec * 1000u + (uint64_t)t.tv_nsec / 1000000u);
}

static int master = -1;
static unsigned long tx_dropped;

static void serial_write(void *ctx, const uint8_t *p, uint16_t n)
{
    (void)ctx;
    while (n) {
        ssize_t w = write(master, p, n);
        if (w <= 0) {
            tx_dropped += n;        /* the PC does not read: the USB chip would drop too */
            return;
        }
        p += w;
        n = (uint16_t)(n - w);
    }
}

static int read_full(int fd, uint8_t *p, size_t n, int timeout_ms)
{
    while (n) {
        struct pollfd pf = {fd, POLLIN, 0};
        if (poll(&pf, 1, timeout_ms) <= 0)
            return -1;
        ssize_t r = read(fd, p, n);
        if (r <= 0)
            return -1;
        p += r;
        n -= (size_t)r;
    }
    return 0;
}

static int radio = -1;

static uint8_t exchange(const rm_radio_job_t *j, uint8_t *ack, uint8_t *ack_len)
{
    uint8_t msg[4 + 32];
    *ack_len = 0;
    if (radio < 0)
        return 0;
    msg[0] = (uint8_t)(3 + j->len);
    msg[1] = (uint8_t)j->module;
    msg[2] = (uint8_t)(j->module >> 8);
    msg[3] = j->arc;
    memcpy(msg + 4, j->payload, j->len);
    if (write(radio, msg, (size_t)(4 + j->len)) != (ssize_t)(4 + j->len))
        goto lost;
    uint8_t n;
    if (read_full(radio, &n, 1, 200) < 0 || n < 1 || n > 33)
        goto lost;
    uint8_t r[33];
    if (read_full(radio, r, n, 200) < 0)
        goto lost;
    *ack_len = (uint8_t)(n - 1);
    memcpy(ack, r + 1, *ack_len);
    return r[0];
lost:
    fprintf(stderr, "gateway_host: radio bridge lost\n");
    close(radio);
    radio = -1;
    return 0;
}

static int connect_tcp(const char *hostport)
{
    char host[128];
    const char *colon = strrchr(hostport, ':');
    if (!colon || (size_t)(colon - hostport) >= sizeof host)
        return -1;
    memcpy(host, hostport, (size_t)(colon - hostport));
    host[colon - hostport] = 0;
    struct addrinfo hints = {0}, *res;
    hints.ai_socktype = SOCK_STREAM;
    if (getaddrinfo(host, colon + 1, &hints, &res) != 0)
        return -1;
    int fd = socket(res->ai_family, SOCK_STREAM, 0);
    if (fd >= 0 && connect(fd, res->ai_addr, res->ai_addrlen) != 0) {
        close(fd);
        fd = -1;
    }
    freeaddrinfo(res);
    if (fd >= 0) {
        int one = 1;
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    return fd;
}

static int peer_open(void)
{
    struct pollfd pf = {master, 0, 0};
    poll(&pf, 1, 0);
    return !(pf.revents & POLLHUP);
}

int main(int argc, char **argv)
{
    uint16_t ids[RM_GW_MAX_MODULES];
    uint8_t n = 0;
    const char *radio_addr = NULL, *ports_file = NULL, *name = "gw0", *gateway_id = NULL;
    uint32_t session = 0;
    for (int i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--modules")) {
            char *s = argv[i + 1], *end;
            while (*s && n < RM_GW_MAX_MODULES) {
                long v = strtol(s, &end, 10);
                if (end == s || v < 1 || v > 65534) {
                    fprintf(stderr, "gateway_host: bad module id list %s\n", argv[i + 1]);
                    return 2;
                }
                ids[n++] = (uint16_t)v;
                s = *end == ',' ? end + 1 : end;
            }
        } else if (!strcmp(argv[i], "--radio")) {
            radio_addr = argv[i + 1];
        } else if (!strcmp(argv[i], "--ports-file")) {
            ports_file = argv[i + 1];
        } else if (!strcmp(argv[i], "--name")) {
            name = argv[i + 1];
        } else if (!strcmp(argv[i], "--id")) {
            gateway_id = argv[i + 1];
            if (strlen(gateway_id) > RM_GW_ID_LEN) {
                fprintf(stderr, "gateway_host: --id longer than %d characters\n", RM_GW_ID_LEN);
                return 2;
            }
        } else if (!strcmp(argv[i], "--session")) {
            char *end;
            unsigned long v = strtoul(argv[i + 1], &end, 0);
            if (*end || v > 0xFFFFFFFFul) {
                fprintf(stderr, "gateway_host: bad --session %s\n", argv[i + 1]);
                return 2;
            }
            session = (uint32_t)v;
        } else {
            fprintf(stderr, "gateway_host: unknown argument %s\n", argv[i]);
            return 2;
        }
    }
    if (!n || !radio_addr) {
        fprintf(stderr, "usage: gateway_host --modules 1,2,3 --radio HOST:PORT [--ports-file F] [--name gw0]\n");
        return 2;
    }
    radio = connect_tcp(radio_addr);
    if (radio < 0) {
        fprintf(stderr, "gateway_host: cannot connect to the radio bridge at %s\n", radio_addr);
        return 1;
    }
    int slave;
    char path[128];
    if (openpty(&master, &slave, path, NULL, NULL) != 0) {
        perror("openpty");
        return 1;
    }
    struct termios t;
    tcgetattr(slave, &t);
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    close(slave);
    fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
    signal(SIGINT, on_stop);
    signal(SIGTERM, on_stop);
    signal(SIGUSR1, on_reset);
    signal(SIGPIPE, SIG_IGN);
    if (ports_file) {
        char tmp[512];
        snprintf(tmp, sizeof tmp, "%s.tmp", ports_file);
        FILE *f = fopen(tmp, "w");
        if (!f || fprintf(f, "{\"%s\": \"%s\"}\n", name, path) < 0 || fclose(f) != 0 || rename(tmp, ports_file) != 0) {
            perror("gateway_host: ports file");
            return 1;
        }
    }
    printf("gateway_host: %s on %s, modules", name, path);
    for (uint8_t i = 0; i < n; i++)
        printf(" %u", ids[i]);
    printf(", gateway state %u bytes\n", (unsigned)sizeof(rm_gateway_t));
    fflush(stdout);

    static rm_gateway_t gw;
    int running = 0;
    while (!stop) {
        int open_now = peer_open();
        if (open_now && (!running || reset_req)) {
            /* the PC opened the port: DTR resets the Nano (here at once; real: ~1.6 s) */
            reset_req = 0;
            running = 1;
            rm_gw_init(&gw, ids, n, gateway_id ? gateway_id : name, session, millis(), serial_write, NULL);
            printf("gateway_host: reset, HELLO sent\n");
            fflush(stdout);
        } else if (!open_now && running) {
            running = 0;            /* port closed: the USB chip holds the Nano in reset */
        }
        if (!running) {
            usleep(2000);
            continue;
        }
        struct pollfd pf = {master, POLLIN, 0};
        poll(&pf, 1, 1);
        uint32_t now = millis();
        if (pf.revents & POLLIN) {
            uint8_t buf[256];
            ssize_t r = read(master, buf, sizeof buf);
            for (ssize_t i = 0; i < r; i++)
                rm_gw_rx_byte(&gw, buf[i], now);
        }
        rm_gw_tick(&gw, now);
        rm_radio_job_t job;
        for (int k = 0; k < 2 && rm_gw_next_radio(&gw, millis(), &job); k++) {
            uint8_t ack[32], ack_len;
            uint8_t attempts = exchange(&job, ack, &ack_len);
            rm_gw_radio_done(&gw, millis(), attempts, ack, ack_len);
        }
    }
    printf("gateway_host: stopped (%lu bytes the PC did not read)\n", tx_dropped);
    return 0;
}
