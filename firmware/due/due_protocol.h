/* Telemetry and command protocol between the DUE and the host.
 *
 * Portable C99 (no board dependency): the firmware and the host test library
 * (tests compile this file for the host and drive it through ctypes) use this one file.
 *
 * Wire format of every frame:
 *
 *     COBS( payload || crc16(payload) as 2 bytes little-endian ) || 0x00
 *
 * COBS (Cheshire and Baker, "Consistent Overhead Byte Stuffing", IEEE/ACM Trans.
 * Networking 7(2), 1999) removes every zero byte so 0x00 delimits frames; a receiver
 * that starts mid-stream resynchronises at the next zero.  The CRC is CRC-16/CCITT-FALSE
 * (polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR; check value of
 * "123456789" is 0x29B1).  All multi-byte fields are little-endian; floats are IEEE-754
 * binary32.  The first payload byte is the frame type.
 *
 * The telemetry record layout is the X-macro DUE_PROTOCOL_TELEMETRY_FIELDS below: the one
 * declaration of the fields, which orchestrator/hardware/telemetry.py reads from this header.
 * Format of each entry (kept one per line for that parser):
 *     X(name, type, unit, "description")     type in u8 u16 u32 i32 f32
 */
#ifndef DUE_PROTOCOL_H
#define DUE_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define PROTOCOL_VERSION 1u

/* ---- frame types (first payload byte) ----------------------------------------- */
#define DUE_PROTOCOL_FRAME_TELEMETRY 0x01u /* firmware -> host, one per decimated step */
#define DUE_PROTOCOL_FRAME_ACK 0x02u       /* firmware -> host, answer to a command */
#define DUE_PROTOCOL_FRAME_BOOT 0x03u      /* firmware -> host, once after reset: type,
    * version, RSTC reset type, watchdog-reset flag, control rate u16, controller present,
    * mode count, telemetry record bytes, HAL in/out struct bytes (11 bytes) */
#define DUE_PROTOCOL_FRAME_COMMAND 0x10u   /* host -> firmware */

/* ---- commands: COMMAND frame = type, sequence u8, command id u8, arguments ------ */
#define DUE_PROTOCOL_CMD_PING 0x00u           /* no arguments */
#define DUE_PROTOCOL_CMD_ARM 0x01u            /* no arguments; refused while a fault is latched */
#define DUE_PROTOCOL_CMD_DISARM 0x02u         /* no arguments; always accepted */
#define DUE_PROTOCOL_CMD_SET_MODE 0x03u       /* u8 mode; only while disarmed */
#define DUE_PROTOCOL_CMD_SET_ADMITTANCE 0x04u /* f32 M_a, f32 B_a, f32 G_a (Eq. 5.1) */
#define DUE_PROTOCOL_CMD_SET_ADVANTAGE 0x05u  /* f32 k_0 (assistance advantage, section 5.1) */
#define DUE_PROTOCOL_CMD_SET_DECIMATION 0x06u /* u16 telemetry decimation (send every n-th step) */
#define DUE_PROTOCOL_CMD_CLEAR_FAULTS 0x07u   /* no arguments; only while disarmed */

/* ---- ACK frame = type, sequence u8, command id u8, status u8 ---------------------- */
#define DUE_PROTOCOL_ACK_OK 0u
#define DUE_PROTOCOL_ACK_BAD_LENGTH 1u   /* argument bytes do not match the command */
#define DUE_PROTOCOL_ACK_OUT_OF_RANGE 2u /* an argument is outside its range (or not finite) */
#define DUE_PROTOCOL_ACK_NOT_ALLOWED 3u  /* refused in the present state (armed, fault latched) */
#define DUE_PROTOCOL_ACK_UNKNOWN 4u      /* unknown command id */
#define DUE_PROTOCOL_ACK_BAD_FRAME 5u    /* not a command frame */

/* ---- ranges of the command arguments (inclusive) ----------------------------------
 * Assumptions (not in the seeds), chosen around the thesis values: Appendix C runs
 * M_a = 0.06 kg m^2, B_a = 3 N m s/rad, G_a = 1..2 N m/rad (adaptive clamp 0.07..20),
 * advantage 2; section 7.3.3 uses advantages 0.5 and 0.73; 0 is low impedance. */
#define DUE_PROTOCOL_MA_MIN 0.005f
#define DUE_PROTOCOL_MA_MAX 1.0f
#define DUE_PROTOCOL_BA_MIN 0.05f
#define DUE_PROTOCOL_BA_MAX 50.0f
#define DUE_PROTOCOL_GA_MIN 0.0f
#define DUE_PROTOCOL_GA_MAX 50.0f
#define DUE_PROTOCOL_ADV_MIN 0.0f
#define DUE_PROTOCOL_ADV_MAX 5.0f
#define DUE_PROTOCOL_DECIM_MIN 1u
#define DUE_PROTOCOL_DECIM_MAX 1000u
#define DUE_PROTOCOL_MODE_COUNT 8u /* modes 0..DUE_PROTOCOL_MODE_COUNT-1 exist */

/* ---- telemetry record ------------------------------------------------------------ */
#define DUE_PROTOCOL_TELEMETRY_FIELDS(X) \
    X(version, u8, "1", "protocol version (PROTOCOL_VERSION)") \
    X(mode, u8, "1", "controller mode (DUE_PROTOCOL_CMD_SET_MODE)") \
    X(seq, u16, "1", "telemetry frame counter, wraps at 65536 (gaps = lost frames)") \
    X(tick, u32, "1", "control step index since boot") \
    X(state, u8, "1", "0 disarmed, 1 armed, 2 fault latched") \
    X(flags, u8, "1", "bit0 enable out, bit1 direction out, bit2 new load-cell sample") \
    X(faults, u16, "1", "faults active in this step (bit mask, safety.h)") \
    X(latched, u16, "1", "faults latched since last clear (bit mask, safety.h)") \
    X(decimation, u16, "1", "telemetry decimation in force") \
    X(motor_counts, i32, "1", "motor quadrature counts (TC0 position counter)") \
    X(loadcell_raw, i32, "1", "last HX711 reading, 24-bit two's complement sign-extended") \
    X(arm_adc, u16, "1", "arm encoder ADC code (A0, 12 bit)") \
    X(loadcell_age, u16, "ms", "age of the last HX711 reading") \
    X(duty, u16, "1", "PWM duty count written, 0..4095 (Eq. 6.2)") \
    X(cycles, u16, "1", "core cycles of the last control step (DWT_CYCCNT), saturates") \
    X(theta_p, f32, "rad", "link (arm) angle theta_p") \
    X(theta_m_n, f32, "rad", "motor angle over gear ratio theta_m/n (logged by the thesis code)") \
    X(theta_ref, f32, "rad", "link reference from the admittance filter (thesis penref)") \
    X(dtheta_p, f32, "rad/s", "link velocity estimate") \
    X(dtheta_m, f32, "rad/s", "motor velocity estimate omega_m (frame of theta_m)") \
    X(tau_act, f32, "N.m", "interaction torque used by the high level (thesis t_int)") \
    X(tau_vsm, f32, "N.m", "VSM torque (Eq. 3.10, thesis Torque_tot)") \
    X(k_vsm, f32, "N.m/rad", "VSM stiffness (Eq. 3.11)") \
    X(tau_pay, f32, "N.m", "payload torque estimate (thesis T_pay)") \
    X(i_cmd, f32, "A", "current command after saturation")

/* Sizes in bytes of the wire types. */
#define DUE_PROTOCOL_SIZE_u8 1u
#define DUE_PROTOCOL_SIZE_u16 2u
#define DUE_PROTOCOL_SIZE_u32 4u
#define DUE_PROTOCOL_SIZE_i32 4u
#define DUE_PROTOCOL_SIZE_f32 4u

/* C types of the wire types. */
typedef uint8_t protocol_u8;
typedef uint16_t protocol_u16;
typedef uint32_t protocol_u32;
typedef int32_t protocol_i32;
typedef float protocol_f32;

struct protocol_telemetry {
#define DUE_PROTOCOL_X_MEMBER(name, type, unit, desc) protocol_##type name;
    DUE_PROTOCOL_TELEMETRY_FIELDS(DUE_PROTOCOL_X_MEMBER)
#undef DUE_PROTOCOL_X_MEMBER
};

/* Bytes of the telemetry record on the wire (after the type byte). */
#define DUE_PROTOCOL_X_SIZE(name, type, unit, desc) +DUE_PROTOCOL_SIZE_##type
#define DUE_PROTOCOL_TELEMETRY_BYTES (0u DUE_PROTOCOL_TELEMETRY_FIELDS(DUE_PROTOCOL_X_SIZE))

/* Largest payload (type byte + record) and the largest encoded frame: COBS adds one
 * byte per started 254 bytes, plus the CRC and the delimiter. */
#define DUE_PROTOCOL_MAX_PAYLOAD 128u
#define DUE_PROTOCOL_MAX_FRAME (DUE_PROTOCOL_MAX_PAYLOAD + 2u + (DUE_PROTOCOL_MAX_PAYLOAD + 2u) / 254u + 2u)

struct protocol_command {
    uint8_t seq;
    uint8_t id;
    uint8_t mode;
    uint16_t decimation;
    float m_a, b_a, g_a;
    float advantage;
};

/* CRC-16/CCITT-FALSE of n bytes. */
uint16_t protocol_crc16(const uint8_t *data, size_t n);

/* COBS-encode n bytes into out (capacity out_cap); returns the encoded length without
 * delimiter, or 0 if out is too small.  Never writes a zero byte. */
size_t protocol_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t out_cap);

/* COBS-decode n bytes (no delimiter) into out; returns the decoded length, or -1 for a
 * malformed block (zero byte inside, code running past the end, output too small). */
long protocol_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_cap);

/* Build a whole frame (COBS of payload+CRC, then 0x00) into out; returns its length or 0
 * when n > DUE_PROTOCOL_MAX_PAYLOAD or out_cap is too small. */
size_t protocol_frame_encode(const uint8_t *payload, size_t n, uint8_t *out, size_t out_cap);

/* Decode one frame's bytes (without the 0x00 delimiter): COBS, then the CRC check.
 * Returns the payload length (CRC removed) or -1 when the frame is malformed, shorter
 * than type + CRC, or its CRC does not match. */
long protocol_frame_decode(const uint8_t *frame, size_t n, uint8_t *payload, size_t cap);

/* Serialise a telemetry record (type byte first) into out; returns bytes written
 * (1 + DUE_PROTOCOL_TELEMETRY_BYTES) or 0 if cap is too small. */
size_t protocol_telemetry_pack(const struct protocol_telemetry *t, uint8_t *out, size_t cap);

/* Parse a command payload with range checks; returns a DUE_PROTOCOL_ACK_* status and fills
 * cmd (seq and id are filled whenever the payload holds them). */
uint8_t protocol_command_parse(const uint8_t *payload, size_t n, struct protocol_command *cmd);

/* Build a command payload (host side and tests); returns bytes written or 0. */
size_t protocol_command_pack(const struct protocol_command *cmd, uint8_t *out, size_t cap);

/* ACK payload: type, seq, command id, status.  Returns 4. */
size_t protocol_ack_pack(uint8_t seq, uint8_t id, uint8_t status, uint8_t *out, size_t cap);

/* Largest telemetry rate the link carries: frames of 'frame_bytes' bytes at 'baud'
 * (10 bits per byte, 8N1), using at most 90 % of it.  Returns 1 if a control rate
 * 'rate_hz' with decimation 'decim' fits, else 0. */
int protocol_link_fits(uint32_t baud, uint32_t rate_hz, uint32_t decim, uint32_t frame_bytes);

#endif /* DUE_PROTOCOL_H */
