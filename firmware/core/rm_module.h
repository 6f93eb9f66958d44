/* RhoMorph module logic (docs/protocol.md §6 "The module's side", failsafe, faults), portable
 * and free of I/O: the caller reads the sensors into rm_mod_inputs_t, hands every received
 * radio payload to rm_mod_on_radio, loads rm_mod_telemetry as the next ACK payload and drives
 * the servo and the coils from rm_mod_outputs_t. */
#ifndef RM_MODULE_H
#define RM_MODULE_H

#include "rm_proto.h"
#include "rm_config.h"

#define RM_COIL_SENSE_NONE 0xFFFFu

typedef struct {
    uint8_t encoder_ok;        /* AS5600 answered on I2C and detects its magnet */
    uint16_t raw_count;        /* 0..4095 */
    uint8_t servo_ok;          /* the servo driver answered */
    int32_t servo_position;    /* multi-turn servo counts */
    uint16_t battery_mv;
    uint16_t coil_ma;          /* measured coil supply current, RM_COIL_SENSE_NONE if not fitted */
} rm_mod_inputs_t;

typedef struct {
    uint8_t servo_valid;       /* 0 until the first servo reading: the servo is not driven */
    int32_t servo_target;
    uint16_t servo_speed;      /* counts/s */
    uint8_t coils;             /* bit k = 1: coil of P_k energised (its magnet released) */
} rm_mod_outputs_t;

typedef struct {
    uint16_t id;
    uint16_t recent[RM_MOD_RECENT_SEQS];
    uint8_t recent_n, recent_next;
    uint16_t last_command_seq;
    uint32_t sequence;
    rm_mod_outputs_t out;
    rm_mod_inputs_t in;        /* latest readings */
    uint16_t raw_good;         /* last good encoder count */
    int32_t pos_good;          /* last good servo position */
    uint8_t have_pos;
    uint16_t flags;            /* current faults */
    uint8_t brownout, radio_fault; /* latched until a telemetry carrying them was fetched */
    uint8_t loaded_latched;    /* the loaded ACK payload carries the latched flags */
    uint8_t failsafe;
    uint8_t low_batt;
    uint32_t last_rx_ms;
    int32_t stall_ref;
    uint32_t stall_since_ms;
    uint32_t coil_bad_since_ms;
    uint8_t coil_bad;
    uint16_t duplicates, malformed, applied, failsafes;
} rm_module_t;

void rm_mod_init(rm_module_t *m, uint16_t id, uint32_t now_ms);
/* New sensor readings; also runs the failsafe and the fault checks. */
void rm_mod_tick(rm_module_t *m, uint32_t now_ms, const rm_mod_inputs_t *in);
/* A payload received on the module's pipe. 1: a command applied; 0: a poll or a duplicate;
 * -1: malformed (ignored). Any payload ends radio silence. */
int rm_mod_on_radio(rm_module_t *m, uint32_t now_ms, const uint8_t *p, uint8_t len);
/* The TELEMETRY radio payload to load as the next ACK payload (24 bytes); increments the
 * telemetry sequence. */
uint8_t rm_mod_telemetry(rm_module_t *m, uint8_t *buf);
uint32_t rm_mod_sizeof(void);

#endif
