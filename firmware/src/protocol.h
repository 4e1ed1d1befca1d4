/*
 * The rig's serial protocol, version 2 (docs/rig-protocol.md).
 *
 * Pure C99: no AVR headers, no allocation, so the same file builds for the
 * ATmega328P, for the host-side unit test (firmware/test/vectors.c) and for
 * the simulator harness (firmware/sim/rigsim.c).
 */
#ifndef IPMC_PROTOCOL_H
#define IPMC_PROTOCOL_H

#include <stdint.h>

#define PROTO_SYNC0 0xA5u
#define PROTO_SYNC1 0x5Au
#define PROTO_VERSION 2u
#define PROTO_MAX_PAYLOAD 32u
#define PROTO_HEADER_LEN 5u /* sync0 sync1 ver type len */
#define PROTO_MAX_FRAME (PROTO_HEADER_LEN + PROTO_MAX_PAYLOAD + 2u) /* 39 */

/* Message types (version 2). */
enum {
    PROTO_SET_VOLTAGE = 0x01,
    PROTO_HEARTBEAT = 0x02,
    PROTO_GET_INFO = 0x03,
    PROTO_CLEAR_FAULTS = 0x04,
    PROTO_SET_CALIBRATION = 0x05,
    PROTO_TELEMETRY = 0x81,
    PROTO_INFO = 0x82,
    PROTO_CALIBRATION = 0x83,
    PROTO_ERROR = 0x8F
};

/* Payload lengths fixed by the spec (version 2). */
#define PROTO_LEN_SET_VOLTAGE 4u
#define PROTO_LEN_HEARTBEAT 2u
#define PROTO_LEN_GET_INFO 0u
#define PROTO_LEN_CLEAR_FAULTS 3u
#define PROTO_LEN_SET_CALIBRATION 22u
#define PROTO_LEN_TELEMETRY 25u
#define PROTO_LEN_INFO 25u
#define PROTO_LEN_CALIBRATION 21u
#define PROTO_LEN_ERROR 2u

/* CLEAR_FAULTS.flags */
#define PROTO_CLEAR_ACCEPT_DEFAULTS 0x01u

/* ERROR codes. */
enum {
    PROTO_ERR_VERSION = 1,      /* detail: the version received */
    PROTO_ERR_UNKNOWN_TYPE = 2, /* detail: the type */
    PROTO_ERR_BAD_LENGTH = 3,   /* detail: the type (version 1 only) */
    PROTO_ERR_REFUSED = 4       /* detail: the type */
};

/* TELEMETRY.faults bits. */
#define PROTO_FAULT_WATCHDOG 0x0001u     /* latched */
#define PROTO_FAULT_CLAMPED 0x0002u      /* not latched */
#define PROTO_FAULT_OVERCURRENT 0x0004u  /* latched */
#define PROTO_FAULT_RX_ERROR 0x0008u     /* not latched */
#define PROTO_FAULT_RESET 0x0010u        /* latched */
#define PROTO_FAULT_DAC 0x0020u          /* latched */
#define PROTO_FAULT_SENSE 0x0040u        /* latched */
#define PROTO_FAULT_UNCALIBRATED 0x0080u /* latched */
#define PROTO_FAULT_STAGE_ON 0x0100u     /* status */
#define PROTO_FAULTS_LATCHED                                              \
    (PROTO_FAULT_WATCHDOG | PROTO_FAULT_OVERCURRENT | PROTO_FAULT_RESET | \
     PROTO_FAULT_DAC | PROTO_FAULT_SENSE | PROTO_FAULT_UNCALIBRATED)

/* INFO.reset_cause bits (MCUSR's on the ATmega328P). */
#define PROTO_RESET_POWER_ON 0x01u
#define PROTO_RESET_EXTERNAL 0x02u
#define PROTO_RESET_BROWN_OUT 0x04u
#define PROTO_RESET_WATCHDOG 0x08u

/* INFO/CALIBRATION.cal_state */
enum {
    PROTO_CAL_DEFAULTS = 0,
    PROTO_CAL_CALIBRATED = 1,
    PROTO_CAL_ACCEPTED = 2
};

/* A frame as it came off the wire (CRC already checked). */
typedef struct {
    uint8_t ver;
    uint8_t type;
    uint8_t len;
    uint8_t payload[PROTO_MAX_PAYLOAD];
} proto_frame_t;

/* The fields SET_CALIBRATION carries (and CALIBRATION reports). */
typedef struct {
    uint32_t board_id;
    uint16_t dac_fs_mv;
    int16_t dac_offset_mv;
    uint32_t current_na_per_count;
    int32_t laser_min_um;
    uint32_t laser_span_um;
} proto_cal_t;

/* A host command, parsed. */
typedef struct {
    uint8_t type;
    uint16_t seq;    /* SET_VOLTAGE, HEARTBEAT, CLEAR_FAULTS, SET_CALIBRATION */
    int16_t mv;      /* SET_VOLTAGE */
    uint8_t flags;   /* CLEAR_FAULTS */
    proto_cal_t cal; /* SET_CALIBRATION */
} proto_cmd_t;

typedef struct {
    uint16_t seq;
    uint32_t t_us;
    uint16_t ack;
    int16_t commanded_mv;
    int16_t applied_mv;
    int16_t measured_mv;
    int32_t current_ua;
    uint16_t laser_adc;
    uint16_t dac_code;
    uint16_t faults;
    uint8_t rx_errors;
} proto_telemetry_t;

typedef struct {
    uint8_t fw_major;
    uint8_t fw_minor;
    uint32_t board_id;
    uint8_t reset_cause;
    uint8_t cal_state;
    uint16_t rating_mv;
    uint16_t hard_limit_mv;
    uint16_t watchdog_ms;
    uint8_t hw_watchdog_ms;
    uint16_t telemetry_hz;
    uint8_t dac_bits;
    uint8_t adc_bits;
    uint16_t laser_full_scale;
    uint16_t overcurrent_ma;
    uint16_t avcc_mv;
} proto_info_t;

typedef struct {
    uint8_t cal_state;
    uint16_t dac_fs_mv;
    int16_t dac_offset_mv;
    uint32_t current_na_per_count;
    int32_t laser_min_um;
    uint32_t laser_span_um;
    uint16_t current_zero_counts;
    uint16_t readback_zero_counts;
} proto_calibration_t;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xorout. */
uint16_t proto_crc16_update(uint16_t crc, uint8_t byte);
uint16_t proto_crc16(const uint8_t *data, uint8_t len);

/*
 * Writes a whole frame (sync, header, payload, CRC) into out, which must hold
 * PROTO_MAX_FRAME bytes. Returns the frame length, or 0 if len > 32.
 * proto_encode_ver exists so tests can build frames of other versions.
 */
uint8_t proto_encode_ver(uint8_t *out, uint8_t ver, uint8_t type,
                         const uint8_t *payload, uint8_t len);
uint8_t proto_encode(uint8_t *out, uint8_t type, const uint8_t *payload,
                     uint8_t len);

/* Message encoders (each returns the frame length). */
uint8_t proto_encode_set_voltage(uint8_t *out, uint16_t seq, int16_t mv);
uint8_t proto_encode_heartbeat(uint8_t *out, uint16_t seq);
uint8_t proto_encode_get_info(uint8_t *out);
uint8_t proto_encode_clear_faults(uint8_t *out, uint16_t seq, uint8_t flags);
uint8_t proto_encode_set_calibration(uint8_t *out, uint16_t seq,
                                     const proto_cal_t *cal);
uint8_t proto_encode_telemetry(uint8_t *out, const proto_telemetry_t *t);
uint8_t proto_encode_info(uint8_t *out, const proto_info_t *info);
uint8_t proto_encode_calibration(uint8_t *out, const proto_calibration_t *c);
uint8_t proto_encode_error(uint8_t *out, uint8_t code, uint8_t detail);

/*
 * Interprets a frame received by the device. Returns 0 and fills cmd, or
 * returns an ERROR code (PROTO_ERR_*) and sets *detail as the spec says.
 * (Range checks of SET_CALIBRATION are the device's: they depend on its
 * rating.)
 */
uint8_t proto_parse_cmd(const proto_frame_t *f, proto_cmd_t *cmd,
                        uint8_t *detail);

/* Host-side parsers of device messages (used by the tests). 0 = ok. */
uint8_t proto_parse_telemetry(const proto_frame_t *f, proto_telemetry_t *t);
uint8_t proto_parse_info(const proto_frame_t *f, proto_info_t *info);
uint8_t proto_parse_calibration(const proto_frame_t *f,
                                proto_calibration_t *c);

/*
 * The header check before waiting (the spec's table): 1 if VER TYPE LEN can
 * start a frame, so its payload and CRC are worth waiting for.
 */
uint8_t proto_header_is_candidate(uint8_t ver, uint8_t type, uint8_t len);

/*
 * Byte-at-a-time decoder with the spec's resynchronisation rule: after A5 5A
 * the header (VER TYPE LEN) is checked before the payload is waited for; a
 * header that is not a candidate, or a candidate whose CRC fails, means the
 * A5 was not a frame start, so exactly that one byte is dropped and the
 * search restarts at the next byte (the bytes already buffered are
 * rescanned, so a real frame that starts inside a rejected one is found).
 */
typedef void (*proto_frame_cb)(const proto_frame_t *f, void *ctx);

typedef struct {
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n;           /* bytes buffered, buf[0] is a candidate A5 */
    uint16_t garbage;    /* bytes dropped outside frames (saturating) */
    uint16_t bad_frames; /* rejected candidates: header, CRC (saturating) */
} proto_decoder_t;

void proto_decoder_init(proto_decoder_t *d);
/* Feeds one byte; calls cb once for every complete frame it yields (0..n). */
void proto_decoder_push(proto_decoder_t *d, uint8_t byte, proto_frame_cb cb,
                        void *ctx);
/*
 * The line is idle (the drive: 3 ms without a byte; the end of a stream):
 * everything buffered is either complete frames or garbage. Rescans,
 * yielding complete frames and dropping one byte whenever what is left is
 * an incomplete candidate (a bad frame if its header was complete, garbage
 * otherwise), until the buffer is empty.
 */
void proto_decoder_idle(proto_decoder_t *d, proto_frame_cb cb, void *ctx);

#endif
