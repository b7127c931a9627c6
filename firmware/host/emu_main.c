/* scalpel-emu: the scalpel's portable core on Linux behind a pseudo-terminal.
 * stdout: line 1 is the path to open; later lines report events ("reopened <path>",
 * "script-end <samples>"). Diagnostics go to stderr. */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "force_script.h"
#include "ldc_sim.h"
#include "pty_link.h"
#include "rng.h"
#include "scalpel.h"
#include "text_proto.h"

#define WRITE_WAIT_MS 20
#define GARBAGE_MAX_BYTES 16

typedef struct {
    scalpel_protocol_t protocol;
    unsigned rate_hz;
    const char *script_path;
    const char *trial;
    double force_scale;
    double script_rate_hz;
    double pause_s;
    double speed;
    double counts_per_newton;
    double noise_counts;
    double drift_counts_per_s;
    double common_drift_counts;
    unsigned long long seed;
    const char *serial;
    const char *link_path;
    double garbage_rate;
    double corrupt_rate;
    unsigned long close_after;
    unsigned reopen_ms;
    unsigned incisions;
    int lossless;
    int wait_for_tare;
} options_t;

typedef struct {
    options_t options;
    pty_link_t link;
    int link_up;
    rng_t fault_rng;
    int faults_armed; /* faults apply to sample writes only */
    double period_s;
    double anchor_s;  /* schedule restarts here after a rate change */
    unsigned long anchor_tick;
    unsigned long tick;
} emulator_t;

static volatile sig_atomic_t stop_requested = 0;

static void on_signal(int signo)
{
    (void)signo;
    stop_requested = 1;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void usage(FILE *out)
{
    fprintf(out,
            "usage: scalpel-emu [options]\n"
            "  --protocol framed|text   wire format (default framed)\n"
            "  --rate HZ                sample rate, 1-2000 (default 30)\n"
            "  --script FILE.csv        force script: columns incision,sample,force [N]\n"
            "  --trial ID               keep only rows whose 'trial' column is ID\n"
            "  --force-scale X          multiply script forces (default 1)\n"
            "  --script-rate HZ         sample rate of the script (default 30)\n"
            "  --incisions N            synthetic trial size without --script (default 12)\n"
            "  --pause S                rest before, between and after incisions (default 2)\n"
            "  --speed X                stream X times faster than real time, 1-20 (default 1):\n"
            "                           the same samples and device times, sooner (demos, tests)\n"
            "  --counts-per-newton X    sensitivity (default 3752)\n"
            "  --noise COUNTS           noise std per channel (default 8)\n"
            "  --drift COUNTS_PER_S     differential drift (default 1)\n"
            "  --common-drift COUNTS    common-mode drift amplitude (default 500)\n"
            "  --seed N                 random seed (default 1)\n"
            "  --serial SN              serial number (default EMU-0001)\n"
            "  --link PATH              keep a symlink PATH -> current pty\n"
            "  --garbage-rate P         probability of a garbage burst before a sample\n"
            "  --corrupt-rate P         probability of one flipped bit in a sample\n"
            "  --close-after N          close the pty after N streamed samples, once\n"
            "  --reopen-ms MS           reopen that long after the close (default 500)\n"
            "  --lossless               wait for a slow host instead of dropping samples\n"
            "  --wait-for-tare          stream rest until the host's first tare ('t'), then\n"
            "                           the script, as a trainee waits for the zero\n");
}

static int parse_double(const char *text, double *out)
{
    char *end = NULL;
    *out = strtod(text, &end);
    return end != text && *end == '\0' && isfinite(*out) ? 0 : -1;
}

static int parse_options(int argc, char **argv, options_t *o)
{
    static const struct option longs[] = {
        {"protocol", required_argument, 0, 'p'},      {"rate", required_argument, 0, 'r'},
        {"script", required_argument, 0, 's'},        {"trial", required_argument, 0, 'T'},
        {"force-scale", required_argument, 0, 'F'},   {"script-rate", required_argument, 0, 'S'},
        {"pause", required_argument, 0, 'P'},         {"counts-per-newton", required_argument, 0, 'k'},
        {"noise", required_argument, 0, 'n'},         {"drift", required_argument, 0, 'd'},
        {"common-drift", required_argument, 0, 'c'},  {"seed", required_argument, 0, 'x'},
        {"serial", required_argument, 0, 'N'},        {"link", required_argument, 0, 'l'},
        {"garbage-rate", required_argument, 0, 'g'},  {"corrupt-rate", required_argument, 0, 'C'},
        {"close-after", required_argument, 0, 'a'},   {"reopen-ms", required_argument, 0, 'o'},
        {"incisions", required_argument, 0, 'i'},     {"help", no_argument, 0, 'h'},
        {"lossless", no_argument, 0, 'L'},   {"wait-for-tare", no_argument, 0, 'W'},
        {"speed", required_argument, 0, 'V'},
        {0, 0, 0, 0}};
    int c;
    double value = 0.0;

    o->protocol = SCALPEL_PROTOCOL_FRAMED;
    o->rate_hz = SCALPEL_RATE_DEFAULT_HZ;
    o->script_path = NULL;
    o->trial = NULL;
    o->force_scale = 1.0;
    o->script_rate_hz = 30.0;
    o->pause_s = 2.0;
    o->speed = 1.0;
    o->counts_per_newton = 3752.0;
    o->noise_counts = 8.0;
    o->drift_counts_per_s = 1.0;
    o->common_drift_counts = 500.0;
    o->seed = 1;
    o->serial = "EMU-0001";
    o->link_path = NULL;
    o->garbage_rate = 0.0;
    o->corrupt_rate = 0.0;
    o->close_after = 0;
    o->reopen_ms = 500;
    o->incisions = 12;
    o->lossless = 0;
    o->wait_for_tare = 0;

    while ((c = getopt_long(argc, argv, "h", longs, NULL)) != -1) {
        const char *name = NULL;
        if (c == 'p') {
            if (strcmp(optarg, "framed") == 0) {
                o->protocol = SCALPEL_PROTOCOL_FRAMED;
            } else if (strcmp(optarg, "text") == 0) {
                o->protocol = SCALPEL_PROTOCOL_TEXT;
            } else {
                fprintf(stderr, "scalpel-emu: --protocol must be framed or text, not %s\n", optarg);
                return -1;
            }
            continue;
        }
        if (c == 's' || c == 'T' || c == 'N' || c == 'l') {
            const char **target = c == 's' ? &o->script_path
                                  : c == 'T' ? &o->trial
                                  : c == 'N' ? &o->serial
                                             : &o->link_path;
            *target = optarg;
            continue;
        }
        if (c == 'L' || c == 'W') {
            *(c == 'L' ? &o->lossless : &o->wait_for_tare) = 1;
            continue;
        }
        if (c == 'h') {
            usage(stdout);
            exit(0);
        }
        if (c == '?') {
            usage(stderr);
            return -1;
        }
        if (parse_double(optarg, &value) != 0) {
            fprintf(stderr, "scalpel-emu: option value '%s' is not a number\n", optarg);
            return -1;
        }
        switch (c) {
        case 'r':
            if (value < SCALPEL_RATE_MIN_HZ || value > SCALPEL_RATE_MAX_HZ || value != floor(value)) {
                name = "--rate must be an integer from 1 to 2000";
            }
            o->rate_hz = (unsigned)value;
            break;
        case 'F': o->force_scale = value; break;
        case 'S':
            if (!(value > 0.0)) name = "--script-rate must be positive";
            o->script_rate_hz = value;
            break;
        case 'P':
            if (value < 0.0) name = "--pause must be >= 0";
            o->pause_s = value;
            break;
        case 'V':
            if (!(value >= 1.0 && value <= 20.0)) name = "--speed must be from 1 to 20";
            o->speed = value;
            break;
        case 'k':
            if (!(value > 0.0)) name = "--counts-per-newton must be positive";
            o->counts_per_newton = value;
            break;
        case 'n':
            if (value < 0.0) name = "--noise must be >= 0";
            o->noise_counts = value;
            break;
        case 'd': o->drift_counts_per_s = value; break;
        case 'c': o->common_drift_counts = value; break;
        case 'x':
            if (value < 0.0) name = "--seed must be >= 0";
            o->seed = (unsigned long long)value;
            break;
        case 'g':
        case 'C':
            if (value < 0.0 || value > 1.0) name = "fault rates must be within [0, 1]";
            *(c == 'g' ? &o->garbage_rate : &o->corrupt_rate) = value;
            break;
        case 'a':
            if (value < 0.0) name = "--close-after must be >= 0";
            o->close_after = (unsigned long)value;
            break;
        case 'o':
            if (value < 0.0) name = "--reopen-ms must be >= 0";
            o->reopen_ms = (unsigned)value;
            break;
        case 'i':
            if (value < 1.0) name = "--incisions must be >= 1";
            o->incisions = (unsigned)value;
            break;
        default:
            usage(stderr);
            return -1;
        }
        if (name != NULL) {
            fprintf(stderr, "scalpel-emu: %s\n", name);
            return -1;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "scalpel-emu: unexpected argument %s\n", argv[optind]);
        return -1;
    }
    return 0;
}

/* Write everything or nothing useful: a pty that cannot take the data means the host is
 * not reading, so the sample is dropped (the host sees a sequence gap). With --lossless the
 * emulator waits for the host instead (tests of what is read rather than of what a slow
 * host loses); the schedule then catches up in a burst. */
static fs_status_t write_all(emulator_t *emu, const uint8_t *data, size_t len)
{
    size_t done = 0;
    while (done < len) {
        ssize_t n = write(emu->link.master, data + done, len - done);
        if (n > 0) {
            done += (size_t)n;
            continue;
        }
        if (n < 0 && errno == EINTR) {
            continue;
        }
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            struct pollfd pfd = {emu->link.master, POLLOUT, 0};
            if (emu->options.lossless && !stop_requested) {
                (void)poll(&pfd, 1, WRITE_WAIT_MS);
                continue;
            }
            if (done == 0) {
                return FS_ERR_NOSPACE;
            }
            if (poll(&pfd, 1, WRITE_WAIT_MS) > 0) {
                continue;
            }
            return FS_ERR_NOSPACE; /* a torn frame: the host resynchronises on the next one */
        }
        return FS_ERR_IO;
    }
    return FS_OK;
}

static fs_status_t emulator_write(void *context, const uint8_t *data, size_t len)
{
    emulator_t *emu = context;
    uint8_t copy[FRAME_WIRE_MAX + TEXT_LINE_MAX];
    fs_status_t status;

    if (!emu->link_up) {
        return FS_ERR_NOSPACE;
    }
    if (!emu->faults_armed || len > sizeof copy) {
        return write_all(emu, data, len);
    }
    if (rng_uniform(&emu->fault_rng) < emu->options.garbage_rate) {
        uint8_t garbage[GARBAGE_MAX_BYTES];
        size_t n = 1u + (size_t)(rng_next(&emu->fault_rng) % GARBAGE_MAX_BYTES);
        size_t i;
        for (i = 0; i < n; ++i) {
            garbage[i] = (uint8_t)rng_next(&emu->fault_rng);
        }
        status = write_all(emu, garbage, n);
        if (status != FS_OK) {
            return status;
        }
    }
    memcpy(copy, data, len);
    if (rng_uniform(&emu->fault_rng) < emu->options.corrupt_rate) {
        size_t at = (size_t)(rng_next(&emu->fault_rng) % len);
        copy[at] ^= (uint8_t)(1u << (rng_next(&emu->fault_rng) % 8u));
    }
    return write_all(emu, copy, len);
}

static fs_status_t emulator_set_rate(void *context, uint16_t rate_hz)
{
    emulator_t *emu = context;
    emu->anchor_s += (double)(emu->tick - emu->anchor_tick) * emu->period_s;
    emu->anchor_tick = emu->tick;
    emu->period_s = 1.0 / (double)rate_hz;
    return FS_OK;
}

static int announce(const char *event, const char *value)
{
    if (event != NULL) {
        printf("%s %s\n", event, value);
    } else {
        printf("%s\n", value);
    }
    return fflush(stdout) == 0 ? 0 : -1;
}

static int load_script(const options_t *o, force_script_t *script, rng_t *rng)
{
    char error[256];
    if (o->script_path == NULL) {
        if (force_script_synthetic(script, o->incisions, o->script_rate_hz, o->pause_s, rng) != 0) {
            fprintf(stderr, "scalpel-emu: out of memory\n");
            return -1;
        }
        return 0;
    }
    if (force_script_load_csv(script, o->script_path, o->trial, o->force_scale,
                              o->script_rate_hz, o->pause_s, error, sizeof error) != 0) {
        fprintf(stderr, "scalpel-emu: %s\n", error);
        return -1;
    }
    return 0;
}

static void read_commands(emulator_t *emu, scalpel_t *scalpel)
{
    uint8_t buffer[256];
    ssize_t n;
    while ((n = read(emu->link.master, buffer, sizeof buffer)) > 0) {
        fs_status_t status = scalpel_receive(scalpel, buffer, (size_t)n);
        if (status != FS_OK) {
            fprintf(stderr, "scalpel-emu: command bytes rejected (status %d)\n", (int)status);
        }
    }
}

static int run(emulator_t *emu, scalpel_t *scalpel, ldc_sim_t *sim, const force_script_t *script)
{
    const options_t *o = &emu->options;
    double start = now_s();
    double reopen_at = 0.0;
    double script_pos = 0.0;
    unsigned long streamed_since_open = 0;
    int closed_once = 0;
    int script_end_announced = 0;
    char count[32];

    emu->anchor_s = 0.0;
    emu->anchor_tick = 0;
    emu->tick = 0;
    emu->period_s = 1.0 / (double)o->rate_hz;

    while (!stop_requested) {
        /* deadline: the sample's device time; it is due at deadline / speed of wall time */
        double deadline = emu->anchor_s + (double)(emu->tick - emu->anchor_tick) * emu->period_s;
        double wait = deadline / o->speed - (now_s() - start);
        if (wait > 0.0) {
            struct timespec timeout;
            struct pollfd pfd = {emu->link_up ? emu->link.master : -1, POLLIN, 0};
            timeout.tv_sec = (time_t)wait;
            timeout.tv_nsec = (long)((wait - (double)timeout.tv_sec) * 1e9);
            if (ppoll(&pfd, 1, &timeout, NULL) > 0 && (pfd.revents & POLLIN)) {
                read_commands(emu, scalpel);
            }
            continue;
        }
        if (!emu->link_up && closed_once && now_s() - start >= reopen_at) {
            if (pty_link_open(&emu->link, o->link_path) != 0) {
                fprintf(stderr, "scalpel-emu: cannot reopen pty: %s\n", strerror(errno));
                return 1;
            }
            emu->link_up = 1;
            streamed_since_open = 0;
            if (announce("reopened", pty_link_path(&emu->link)) != 0) {
                return 1;
            }
        }
        {
            int streaming = scalpel_is_streaming(scalpel);
            /* --wait-for-tare: rest (the script holds) until the host has tared once */
            int cutting = streaming && (!o->wait_for_tare || scalpel->counters.tares > 0u);
            double force = cutting ? force_script_at(script, script_pos) : 0.0;
            scalpel_channel_raw_t active, reference;
            fs_status_t status;
            ldc_sim_sample(sim, force, deadline, &active, &reference);
            emu->faults_armed = streaming;
            status = scalpel_process_sample(scalpel, (unsigned long long)llround(deadline * 1e6),
                                            active, reference);
            emu->faults_armed = 0;
            if (status != FS_OK && status != FS_ERR_NOSPACE && status != FS_ERR_SENSOR) {
                fprintf(stderr, "scalpel-emu: sample not sent (status %d)\n", (int)status);
            }
            if (cutting) {
                script_pos += script->rate_hz * emu->period_s;
            }
            if (streaming) {
                ++streamed_since_open;
            }
        }
        ++emu->tick;
        if (!script_end_announced && script_pos >= (double)script->length) {
            script_end_announced = 1;
            snprintf(count, sizeof count, "%lu", (unsigned long)scalpel->next_seq);
            if (announce("script-end", count) != 0) {
                return 1;
            }
        }
        if (o->close_after > 0 && !closed_once && emu->link_up &&
            streamed_since_open >= o->close_after) {
            closed_once = 1;
            pty_link_close(&emu->link);
            emu->link_up = 0;
            reopen_at = now_s() - start + (double)o->reopen_ms / 1000.0;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    static emulator_t emu;
    static scalpel_t scalpel;
    scalpel_config_t config;
    ldc_sim_t sim;
    force_script_t script;
    rng_t script_rng;
    struct sigaction action;
    fs_status_t status;
    int result;

    if (parse_options(argc, argv, &emu.options) != 0) {
        return 2;
    }
    rng_seed(&script_rng, emu.options.seed ^ 0x5C0001ull);
    rng_seed(&emu.fault_rng, emu.options.seed ^ 0xFA0175ull);
    if (load_script(&emu.options, &script, &script_rng) != 0) {
        return 2;
    }
    if (ldc_sim_init(&sim, emu.options.counts_per_newton, emu.options.noise_counts,
                     emu.options.drift_counts_per_s, emu.options.common_drift_counts,
                     emu.options.seed) != FS_OK) {
        fprintf(stderr, "scalpel-emu: invalid simulated sensor settings\n");
        return 2;
    }
    config.protocol = emu.options.protocol;
    config.rate_hz = (uint16_t)emu.options.rate_hz;
    config.serial = emu.options.serial;
    config.sensor = sensor_default_config();
    config.write = emulator_write;
    config.set_rate = emulator_set_rate;
    config.context = &emu;
    status = scalpel_init(&scalpel, &config);
    if (status != FS_OK) {
        fprintf(stderr, "scalpel-emu: core rejected the configuration (status %d); "
                        "--serial is limited to 24 characters\n", (int)status);
        return 2;
    }
    memset(&action, 0, sizeof action);
    action.sa_handler = on_signal;
    sigaction(SIGINT, &action, NULL);
    sigaction(SIGTERM, &action, NULL);
    signal(SIGPIPE, SIG_IGN);

    if (pty_link_open(&emu.link, emu.options.link_path) != 0) {
        fprintf(stderr, "scalpel-emu: cannot open a pseudo-terminal: %s\n", strerror(errno));
        return 1;
    }
    emu.link_up = 1;
    if (announce(NULL, pty_link_path(&emu.link)) != 0) {
        return 1;
    }
    fprintf(stderr, "scalpel-emu: %s protocol, %u Hz, %zu incisions, %zu script samples\n",
            emu.options.protocol == SCALPEL_PROTOCOL_TEXT ? "text" : "framed",
            emu.options.rate_hz, script.incisions, script.length);
    result = run(&emu, &scalpel, &sim, &script);
    if (emu.link_up) {
        pty_link_close(&emu.link);
    }
    force_script_free(&script);
    fprintf(stderr, "scalpel-emu: sent %lu, dropped %lu, sensor errors %lu, bad commands %lu\n",
            (unsigned long)scalpel.counters.samples_sent,
            (unsigned long)scalpel.counters.samples_dropped,
            (unsigned long)scalpel.counters.sensor_errors,
            (unsigned long)scalpel.counters.bad_commands);
    return result;
}
