/*
 * alc_codec.h: the controller's side of the ALC controller protocol, version 3 (PROTOCOL.md),
 * in C99 for a real-time target: encode and decode every frame type, with its CRC-32C, its
 * SipHash-2-4 MAC and its replay counter.
 *
 * No allocation, no global state, and nothing of libc beyond string.h (memcpy, memset) and
 * stdint.h. A decoded SAMPLE_BLOCK fragment points into the datagram it was read from; an
 * encoded one is copied from the caller's buffer. Doubles travel bit for bit (NaN payloads
 * kept). Every function is reentrant. The Rust crate `alc-bridge` is the reference: its tests
 * compile this file and check it against the Rust codec both ways.
 */
#ifndef ALC_CODEC_H
#define ALC_CODEC_H

#include <stdint.h>
#include <string.h>

/* Version 4: SET_ERRORS carries 47 floats (issue 16's error sources). */
#define ALC_WIRE_VERSION 4
/* The first version with the replay counter and MAC trailer. */
#define ALC_FIRST_AUTHENTICATED_VERSION 3
#define ALC_HEADER_LEN 24
#define ALC_AUTH_LEN 16
#define ALC_CRC_LEN 4
#define ALC_OVERHEAD_LEN (ALC_HEADER_LEN + ALC_AUTH_LEN + ALC_CRC_LEN)
#define ALC_MAX_DATAGRAM_LEN 1400
#define ALC_MAX_PAYLOAD_LEN (ALC_MAX_DATAGRAM_LEN - ALC_OVERHEAD_LEN)
#define ALC_FRAGMENT_HEADER_LEN 16
#define ALC_FRAGMENT_DATA_LEN (ALC_MAX_PAYLOAD_LEN - ALC_FRAGMENT_HEADER_LEN)
#define ALC_MAX_NAME_LEN 64
#define ALC_REASON_LEN 160
#define ALC_MAX_FAULT_TEXT_LEN 255
#define ALC_ERROR_VALUE_FLOATS 47
#define ALC_FLAG_RETRANSMIT 1u

/* Message types (header byte 6). */
enum alc_type {
    ALC_HELLO = 1,
    ALC_HELLO_ACK = 2,
    ALC_SAMPLE_BLOCK = 3,
    ALC_COMMAND = 4,
    ALC_ACK = 5,
    ALC_HEARTBEAT = 6,
    ALC_FAULT = 7,
    ALC_BLOCK_REQUEST = 8
};

/* Command kinds (alc_plant::CommandCode). */
enum alc_kind {
    ALC_LEVITATE = 1,
    ALC_SET_FREQUENCY = 2,
    ALC_EXCITATION = 3,
    ALC_CANCELLATION = 4,
    ALC_ALL_STOP = 5,
    ALC_HEARTBEAT_COMMAND = 6,
    ALC_ERROR_SEED = 7,
    ALC_ERROR_VALUES = 8,
    ALC_RESET = 9
};

/* Results: a length (>= 0) or one of these, in the order the checks run (PROTOCOL.md §2). */
enum alc_error {
    ALC_E_TOO_SHORT = -1,
    ALC_E_TOO_LONG = -2,
    ALC_E_BAD_MAGIC = -3,
    ALC_E_UNSUPPORTED_VERSION = -4,
    ALC_E_LENGTH_MISMATCH = -5,
    ALC_E_BAD_CRC = -6,
    ALC_E_BAD_MAC = -7,
    ALC_E_UNKNOWN_TYPE = -8,
    ALC_E_MALFORMED = -9,
    ALC_E_NO_ROOM = -10
};

typedef struct {
    uint16_t min_version;
    uint16_t max_version;
    uint64_t bridge_nonce;
} alc_hello;

typedef struct {
    uint8_t status; /* 0 accepted, 1 version unsupported */
    uint16_t version, min_version, max_version;
    uint64_t bridge_nonce;
    double sample_rate_hz;
    uint8_t accelerometers;
    uint8_t has_truth;
    uint32_t block_period_us;
    uint32_t watchdog_timeout_ms;
    uint64_t next_block_seq;
    /* shaker_force_n, coil_current_a, nominal_gap_m, touchdown_gap_m, accel_range_m_s2,
       housing_mass_kg */
    double limits[6];
    uint8_t name_len;
    char name[ALC_MAX_NAME_LEN];
    /* freq_min_rad_s, freq_max_rad_s, static_min_n, static_max_n, design_preload_n (NaN when a
       refusal ends before them) */
    double ranges[5];
} alc_hello_ack;

typedef struct {
    uint64_t block_seq;
    uint16_t index, count;
    uint32_t total_len;
    uint16_t data_len;
    const uint8_t *data;
} alc_fragment;

typedef struct {
    uint64_t request_id;
    uint64_t command_id;
    uint8_t kind; /* enum alc_kind */
    uint8_t on;   /* ALC_LEVITATE */
    double floats[3]; /* SET_FREQUENCY 1, EXCITATION 3, CANCELLATION 2 */
    uint64_t seed;    /* ERROR_SEED */
    double error_values[ALC_ERROR_VALUE_FLOATS]; /* ERROR_VALUES, then noise_seed */
    uint64_t noise_seed;
} alc_command;

typedef struct {
    uint64_t request_id;
    uint64_t command_id;
    uint8_t accepted;
    uint64_t effective_sample;
    uint8_t reason_len;
    char reason[ALC_REASON_LEN];
} alc_ack;

typedef struct {
    uint64_t uptime_ms;
    uint8_t watchdog_tripped;
} alc_heartbeat;

typedef struct {
    uint16_t code;
    uint8_t text_len;
    char text[ALC_MAX_FAULT_TEXT_LEN];
} alc_fault;

typedef struct {
    uint16_t version;
    uint8_t type; /* enum alc_type */
    uint8_t flags;
    uint64_t session_id;
    uint32_t seq;
    uint64_t counter; /* the sender's replay counter, strictly increasing */
    union {
        alc_hello hello;
        alc_hello_ack hello_ack;
        alc_fragment fragment;
        alc_command command;
        alc_ack ack;
        alc_heartbeat heartbeat;
        alc_fault fault;
        uint64_t block_request_id;
    } u;
} alc_frame;

/* CRC-32C (Castagnoli, reflected 0x82F63B78) of n bytes. */
uint32_t alc_crc32c(const uint8_t *bytes, size_t n);

/* SipHash-2-4 of n bytes under a 16-byte key. */
uint64_t alc_siphash24(const uint8_t key[16], const uint8_t *bytes, size_t n);

/* Writes frame f, sealed with key, into out (cap bytes); returns its length or ALC_E_NO_ROOM
   (also for a payload above ALC_MAX_PAYLOAD_LEN) or ALC_E_MALFORMED (unknown type or kind, or a
   text longer than its field). */
int alc_encode(const alc_frame *f, const uint8_t key[16], uint8_t *out, size_t cap);

/* Reads one datagram into f, checking it as the Rust codec does; returns 0 or an alc_error. */
int alc_decode(const uint8_t *bytes, size_t n, const uint8_t key[16], alc_frame *f);

#endif
