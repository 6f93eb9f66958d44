/* Firmware constants shared by the host and AVR builds (protocol numbers: docs/protocol.md). */
#ifndef RM_CONFIG_H
#define RM_CONFIG_H

#define RM_FIRMWARE_ID_GW  "RMGW1.1"      /* HELLO firmware_id, 8 chars NUL padded (1.1: identity block) */
#define RM_GW_MAX_MODULES 24               /* 1200 slots/s / 50 Hz */
#define RM_GW_DEFAULT_ID "gw0"             /* HELLO gateway_id without an EEPROM v2 configuration */
#define RM_GW_WINDOW 3                     /* command queue = the window in HELLO */
#define RM_GW_DUP_TABLE 64                 /* delivered (module, seq) pairs remembered */
#define RM_GW_DEFAULT_PERIOD_MS 20         /* poll period until TELEMETRY_RATE */
#define RM_GW_STATUS_PERIOD_MS 1000
#define RM_RADIO_SLOTS_PER_S 1200u
#define RM_ARC_COMMAND 5                   /* nRF24 auto-retransmit count for commands */
#define RM_ARC_POLL 1                      /* ... and for polls */
#define RM_RF_CHANNEL_DEFAULT 76

#define RM_MOD_RECENT_SEQS 16              /* module duplicate rule */
#define RM_MOD_FAILSAFE_MS 1000            /* radio silence before the module holds */
#define RM_MOD_DEFAULT_SPEED 13500         /* servo counts/s when max_speed is 0 */
#define RM_MOD_MAX_SPEED 13500
#define RM_MOD_LOW_BATTERY_MV 11100
#define RM_MOD_BATTERY_HYST_MV 100
#define RM_MOD_STALL_MS 500                /* commanded, position unchanged this long: stall */
#define RM_MOD_STALL_TOL 8                 /* counts: at the target / moved */
#define RM_MOD_COIL_MA 500                 /* current of one energised coil */
#define RM_MOD_COIL_TOL_MA 250             /* |measured - expected| above this: driver fault */
#define RM_MOD_COIL_FAULT_MS 100           /* ... for this long */

#endif
