/* DUE firmware: start-up, the control interrupt, the command channel.
 *
 * Timing: TC3 interrupts at DUE_CONTROL_HZ.  The interrupt reads the sensors (ADC
 * conversion of A0 started first, quadrature count, the newest HX711 sample that the
 * main loop clocked in), runs the control step, applies the safety layer, writes the
 * ESCON outputs and, every 'decimation' steps, hands one telemetry frame to the PDC
 * (no CPU time per byte).  Its duration in core cycles (DWT_CYCCNT) goes out in the
 * telemetry field 'cycles'; a step longer than the period raises DUE_FAULT_OVERRUN.
 *
 * The main loop clocks the HX711 in when it is ready, decodes command frames, and kicks
 * the watchdog only while the control interrupt keeps running.
 */
#include <string.h>

#include "due_board.h"
#include "due_config.h"
#include "due_control.h"
#include "due_protocol.h"
#include "due_safety.h"
#include "sam3x8e.h"

#define PERIOD_CYCLES (DUE_MCK_HZ / DUE_CONTROL_HZ)

/* Link budget checked at compile time: one telemetry frame per step at the default
 * decimation fits in 90 % of the link (protocol_link_fits does the same at run time). */
#define TELEMETRY_FRAME_BYTES (1u + DUE_PROTOCOL_TELEMETRY_BYTES + 2u + 2u)
typedef char link_budget_check[(100ull * TELEMETRY_FRAME_BYTES * DUE_CONTROL_HZ <=
                                9ull * DUE_BAUD * DUE_DECIMATION_DEFAULT)
                                   ? 1
                                   : -1];

/* ---- shared between the interrupt and the main loop -------------------------------- */
static struct due_safety safety;
static struct due_safety_limits limits;
static volatile uint32_t tick;
static volatile uint32_t decimation = DUE_DECIMATION_DEFAULT;

/* HX711 mailbox: main loop writes sample then bumps seq; the interrupt reads both. */
static volatile int32_t hx_sample;
static volatile uint32_t hx_seq;

/* Parameter mailbox: main writes 'pending' while the flag is 0, then sets it;
 * the interrupt copies when the flag is 1 and clears it (1 = new mode, 2 = params). */
static struct due_params params, pending;
static volatile uint32_t pending_flag;

/* Acknowledgement waiting to go out ahead of the next telemetry frame. */
static uint8_t ack_frame[16];
static volatile uint32_t ack_len;

static void send_boot_frame(int watchdog_reset)
{
    uint8_t payload[12], frame[32];
    payload[0] = DUE_PROTOCOL_FRAME_BOOT;
    payload[1] = (uint8_t)PROTOCOL_VERSION;
    payload[2] = (uint8_t)RSTC_SR_RSTTYP(RSTC_SR);
    payload[3] = (uint8_t)(watchdog_reset ? 1u : 0u);
    payload[4] = (uint8_t)(DUE_CONTROL_HZ & 0xFFu);
    payload[5] = (uint8_t)(DUE_CONTROL_HZ >> 8);
    payload[6] = (uint8_t)due_control_present();
    payload[7] = (uint8_t)due_control_mode_count();
    payload[8] = (uint8_t)DUE_PROTOCOL_TELEMETRY_BYTES;
    payload[9] = (uint8_t)due_hal_in_size; /* HAL layout, checked by the host tools */
    payload[10] = (uint8_t)due_hal_out_size;
    size_t n = protocol_frame_encode(payload, 11u, frame, sizeof frame);
    while (board_usart_tx_busy()) {
    }
    (void)board_usart_send(frame, (uint32_t)n);
}

/* ---- the control interrupt, stage by stage ---------------------------------------------
 * Each stage has one caller, control_timer_irq, which runs them in the order below (GCC
 * inlines them).  Accesses to the shared (volatile) variables and to the peripherals stay in
 * this order: the mailboxes with the main loop (parameters, HX711, acknowledgement) rely on it. */

/* Parameter mailbox: a new mode (flag 1) re-initialises the controller, new parameters
 * (flag 2) are taken when the controller accepts them; the flag goes back to 0. */
static void apply_pending_params(void)
{
    if (pending_flag == 1u) {
        params = pending;
        (void)due_control_init(&params, 1.0f / (float)DUE_CONTROL_HZ);
        pending_flag = 0u;
    } else if (pending_flag == 2u) {
        if (due_control_set_params(&pending)) {
            params = pending;
        }
        pending_flag = 0u;
    }
}

/* HX711 mailbox: the newest sample (seq read before the sample), whether it is one not seen
 * before, and its age and validity for the safety layer. */
static void take_loadcell_sample(struct due_hal_in *in, struct due_safety_inputs *si)
{
    static uint32_t last_hx_seq, hx_age_ms, hx_valid;
    uint32_t seq = hx_seq;
    in->loadcell_raw = hx_sample;
    in->loadcell_new = (uint8_t)(seq != last_hx_seq);
    if (in->loadcell_new) {
        last_hx_seq = seq;
        hx_age_ms = 0u;
        hx_valid = 1u;
    } else if (hx_age_ms < 0xFFFFu) {
        hx_age_ms += 1000u / DUE_CONTROL_HZ;
    }
    si->loadcell_raw = in->loadcell_raw;
    si->loadcell_age_ms = (uint16_t)(hx_age_ms > 0xFFFFu ? 0xFFFFu : hx_age_ms);
    si->loadcell_valid = (uint8_t)hx_valid;
}

/* Sensors: quadrature count, load cell, then the A0 conversion started on entry; the HAL
 * inputs of the control step and the sensor part of the safety inputs. */
static void read_sensors(struct due_hal_in *in, struct due_safety_inputs *si)
{
    memset(in, 0, sizeof *in);
    in->motor_counts = board_qdec_count();
    take_loadcell_sample(in, si);
    uint16_t adc = 0u;
    int adc_ok = board_adc_read(&adc);
    in->arm_adc = adc;
    si->arm_adc = in->arm_adc;
    si->adc_timeout = (uint8_t)!adc_ok;
}

/* Safety layer (due_safety.c): the rest of its inputs (decoder, overrun of the previous
 * interrupt, the control step's outputs); returns the active faults. */
static uint16_t check_safety(struct due_safety_inputs *si, const struct due_hal_out *out,
                             uint32_t overran)
{
    si->qdec_error = (uint8_t)board_qdec_error();
    si->overrun = (uint8_t)overran;
    si->controller_fault = (uint8_t)(out->faults != 0u);
    si->theta_p = out->theta_p;
    si->theta_m_n = out->theta_m_n;
    si->i_cmd = out->i_cmd;
    si->outputs_sum = out->theta_ref + out->dtheta_p + out->dtheta_m + out->tau_act + out->tau_vsm +
                      out->k_vsm + out->tau_pay;
    return due_safety_check(&safety, &limits, si);
}

/* ESCON: duty and direction of the control step, enabled only when both the safety layer
 * and the step allow it; returns that enable. */
static int drive_motor(const struct due_hal_out *out)
{
    int enable = due_safety_motor_enabled(&safety) && out->enable;
    board_escon_write(out->duty, out->dir, enable);
    return enable;
}

/* 1 on every 'decimation'-th interrupt: a telemetry frame is due. */
static int telemetry_due(void)
{
    static uint32_t sent;
    if (++sent >= decimation) {
        sent = 0u;
        return 1;
    }
    return 0;
}

/* The telemetry frame of interrupt k (t0: its first cycle count; 'cycles' is taken here). */
static void pack_telemetry(struct protocol_telemetry *t, uint32_t k, uint32_t t0,
                           const struct due_hal_in *in, const struct due_hal_out *out,
                           const struct due_safety_inputs *si, uint16_t active, int enable)
{
    static uint16_t telemetry_seq;
    t->version = (uint8_t)PROTOCOL_VERSION;
    t->mode = (uint8_t)params.mode;
    t->seq = telemetry_seq++;
    t->tick = k;
    t->state = (uint8_t)safety.state;
    t->flags = (uint8_t)((enable ? 1u : 0u) | (out->dir ? 2u : 0u) |
                         (in->loadcell_new ? 4u : 0u));
    t->faults = active;
    t->latched = safety.latched;
    t->decimation = (uint16_t)decimation;
    t->motor_counts = in->motor_counts;
    t->loadcell_raw = in->loadcell_raw;
    t->arm_adc = in->arm_adc;
    t->loadcell_age = si->loadcell_age_ms;
    t->duty = enable ? out->duty : 409u;
    uint32_t c = board_cycles() - t0;
    t->cycles = (uint16_t)(c > 0xFFFFu ? 0xFFFFu : c);
    t->theta_p = out->theta_p;
    t->theta_m_n = out->theta_m_n;
    t->theta_ref = out->theta_ref;
    t->dtheta_p = out->dtheta_p;
    t->dtheta_m = out->dtheta_m;
    t->tau_act = out->tau_act;
    t->tau_vsm = out->tau_vsm;
    t->k_vsm = out->k_vsm;
    t->tau_pay = out->tau_pay;
    t->i_cmd = enable ? out->i_cmd : 0.0f;
}

/* Unless the PDC is still busy: the waiting acknowledgement (if any) and the telemetry frame
 * in one transfer. */
static void send_telemetry(const struct protocol_telemetry *t)
{
    uint8_t payload[1u + DUE_PROTOCOL_TELEMETRY_BYTES];
    uint8_t frame[sizeof ack_frame + DUE_PROTOCOL_MAX_FRAME];
    size_t pre = 0u;
    if (!board_usart_tx_busy()) {
        if (ack_len != 0u) {
            pre = ack_len;
            memcpy(frame, ack_frame, pre);
            ack_len = 0u;
        }
        size_t np = protocol_telemetry_pack(t, payload, sizeof payload);
        size_t nf = protocol_frame_encode(payload, np, frame + pre, sizeof frame - pre);
        (void)board_usart_send(frame, (uint32_t)(pre + nf));
    }
}

void control_timer_irq(void);
void control_timer_irq(void)
{
    static uint32_t overran; /* the previous interrupt took longer than the period */
    uint32_t t0 = board_cycles();
    board_control_timer_ack();
    board_adc_start();

    apply_pending_params();
    struct due_hal_in in;
    struct due_safety_inputs si;
    read_sensors(&in, &si);
    struct due_hal_out out;
    due_control_step(&in, &out);
    uint16_t active = check_safety(&si, &out, overran);
    int enable = drive_motor(&out);
    uint32_t k = tick;
    tick = k + 1u;
    if (telemetry_due()) {
        struct protocol_telemetry t;
        pack_telemetry(&t, k, t0, &in, &out, &si, active, enable);
        send_telemetry(&t);
    }
    overran = (board_cycles() - t0) > PERIOD_CYCLES;
}

/* ---- command channel ------------------------------------------------------------- */
static void queue_ack(uint8_t seq, uint8_t id, uint8_t status)
{
    uint8_t payload[4];
    size_t n = protocol_ack_pack(seq, id, status, payload, sizeof payload);
    uint32_t pm = irq_save();
    if (ack_len == 0u) {
        ack_len = (uint32_t)protocol_frame_encode(payload, n, ack_frame, sizeof ack_frame);
    }
    irq_restore(pm);
}

static uint8_t apply_command(const struct protocol_command *c)
{
    uint8_t status = DUE_PROTOCOL_ACK_OK;
    uint32_t pm;
    switch (c->id) {
    case DUE_PROTOCOL_CMD_PING:
        break;
    case DUE_PROTOCOL_CMD_ARM:
        pm = irq_save();
        status = due_safety_arm(&safety) ? DUE_PROTOCOL_ACK_OK : DUE_PROTOCOL_ACK_NOT_ALLOWED;
        irq_restore(pm);
        break;
    case DUE_PROTOCOL_CMD_DISARM:
        pm = irq_save();
        due_safety_disarm(&safety);
        irq_restore(pm);
        break;
    case DUE_PROTOCOL_CMD_CLEAR_FAULTS:
        pm = irq_save();
        status = due_safety_clear(&safety) ? DUE_PROTOCOL_ACK_OK : DUE_PROTOCOL_ACK_NOT_ALLOWED;
        irq_restore(pm);
        break;
    case DUE_PROTOCOL_CMD_SET_MODE:
        if (c->mode >= due_control_mode_count()) {
            status = DUE_PROTOCOL_ACK_OUT_OF_RANGE;
        } else if (safety.state == DUE_ARMED || pending_flag != 0u) {
            status = DUE_PROTOCOL_ACK_NOT_ALLOWED;
        } else {
            pending = params;
            pending.mode = c->mode;
            pending_flag = 1u;
        }
        break;
    case DUE_PROTOCOL_CMD_SET_ADMITTANCE:
    case DUE_PROTOCOL_CMD_SET_ADVANTAGE:
        if (pending_flag != 0u) {
            status = DUE_PROTOCOL_ACK_NOT_ALLOWED;
            break;
        }
        pending = params;
        if (c->id == DUE_PROTOCOL_CMD_SET_ADMITTANCE) {
            pending.m_a = c->m_a;
            pending.b_a = c->b_a;
            pending.g_a = c->g_a;
        } else {
            pending.advantage = c->advantage;
        }
        pending_flag = 2u;
        break;
    case DUE_PROTOCOL_CMD_SET_DECIMATION:
        if (!protocol_link_fits(DUE_BAUD, DUE_CONTROL_HZ, c->decimation, TELEMETRY_FRAME_BYTES)) {
            status = DUE_PROTOCOL_ACK_OUT_OF_RANGE;
        } else {
            decimation = c->decimation;
        }
        break;
    default:
        status = DUE_PROTOCOL_ACK_UNKNOWN;
        break;
    }
    return status;
}

static void handle_frame(const uint8_t *frame, size_t n)
{
    uint8_t payload[DUE_PROTOCOL_MAX_PAYLOAD];
    long len = protocol_frame_decode(frame, n, payload, sizeof payload);
    if (len < 0) {
        return; /* corrupt: dropped, the host retries on a missing ACK */
    }
    struct protocol_command c;
    uint8_t status = protocol_command_parse(payload, (size_t)len, &c);
    if (status == DUE_PROTOCOL_ACK_OK) {
        status = apply_command(&c);
    }
    queue_ack(c.seq, c.id, status);
}

int main(void)
{
    board_clock_init();
    int watchdog_reset = board_reset_was_watchdog();
    board_watchdog_init();
    board_escon_init(); /* motor disabled before anything else runs */
    board_cycles_init();
    board_qdec_init();
    board_adc_init();
    board_hx711_init();
    board_usart_init();
    SCB_SHCSR |= SCB_SHCSR_USGFAULTENA | SCB_SHCSR_BUSFAULTENA | SCB_SHCSR_MEMFAULTENA;
    SCB_CCR |= SCB_CCR_DIV_0_TRP;

    due_safety_limits_default(&limits);
    due_safety_init(&safety, watchdog_reset, due_control_present());
    due_control_default_params(&params);
    (void)due_control_init(&params, 1.0f / (float)DUE_CONTROL_HZ);
    send_boot_frame(watchdog_reset);
    board_control_timer_init(DUE_CONTROL_HZ);
    irq_enable_all();

    uint8_t rx[DUE_PROTOCOL_MAX_FRAME];
    size_t rx_n = 0u;
    int rx_overflow = 0;
    uint32_t kicked_at = tick;
    for (;;) {
        if (board_hx711_ready()) {
            hx_sample = board_hx711_read();
            hx_seq = hx_seq + 1u;
        }
        uint8_t ch;
        while (board_usart_getc(&ch)) {
            if (ch == 0u) {
                if (!rx_overflow && rx_n > 0u) {
                    handle_frame(rx, rx_n);
                }
                rx_n = 0u;
                rx_overflow = 0;
            } else if (rx_n < sizeof rx) {
                rx[rx_n++] = ch;
            } else {
                rx_overflow = 1;
            }
        }
        if (tick != kicked_at) { /* the control interrupt is alive */
            kicked_at = tick;
            board_watchdog_kick();
        }
    }
}
