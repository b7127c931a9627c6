#include "force_script.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE_MAX_LEN 512
#define MAX_COLUMNS 16

typedef struct {
    long incision;
    long sample;
    double force;
    size_t order; /* index of the row's incision in order of appearance */
} script_row_t;

static int compare_rows(const void *a, const void *b)
{
    const script_row_t *x = a;
    const script_row_t *y = b;
    if (x->order != y->order) {
        return x->order < y->order ? -1 : 1;
    }
    return (x->sample > y->sample) - (x->sample < y->sample);
}

/* Split line in place on commas; returns the number of fields. */
static int split_csv(char *line, char *fields[MAX_COLUMNS])
{
    int n = 0;
    char *p = line;
    line[strcspn(line, "\r\n")] = '\0';
    while (n < MAX_COLUMNS) {
        fields[n++] = p;
        p = strchr(p, ',');
        if (p == NULL) {
            break;
        }
        *p++ = '\0';
    }
    return n;
}

static int column_index(char *fields[MAX_COLUMNS], int n, const char *name)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (strcmp(fields[i], name) == 0) {
            return i;
        }
    }
    return -1;
}

static int build_timeline(force_script_t *script, const script_row_t *rows, size_t n_rows,
                          size_t incisions, double rate_hz, double pause_s)
{
    size_t pause = (size_t)lround(pause_s * rate_hz);
    size_t length = n_rows + pause * (incisions + 1u);
    size_t i;
    size_t at = pause;

    script->force = calloc(length > 0 ? length : 1u, sizeof(double));
    if (script->force == NULL) {
        return -1;
    }
    for (i = 0; i < n_rows; ++i) {
        if (i > 0 && rows[i].order != rows[i - 1].order) {
            at += pause;
        }
        script->force[at++] = rows[i].force;
    }
    script->length = length;
    script->incisions = incisions;
    script->rate_hz = rate_hz;
    return 0;
}

int force_script_load_csv(force_script_t *script, const char *path, const char *trial,
                          double scale, double rate_hz, double pause_s, char *error,
                          size_t error_cap)
{
    FILE *file = fopen(path, "r");
    char line[LINE_MAX_LEN];
    char *fields[MAX_COLUMNS];
    int n_fields;
    int col_incision, col_sample, col_force, col_trial;
    script_row_t *rows = NULL;
    size_t n_rows = 0, cap = 0, incisions = 0, line_no = 1;
    long last_incision = 0;
    int result;

    memset(script, 0, sizeof *script);
    if (file == NULL) {
        snprintf(error, error_cap, "cannot open force script %s", path);
        return -1;
    }
    if (fgets(line, sizeof line, file) == NULL) {
        snprintf(error, error_cap, "%s is empty", path);
        fclose(file);
        return -1;
    }
    n_fields = split_csv(line, fields);
    col_incision = column_index(fields, n_fields, "incision");
    col_sample = column_index(fields, n_fields, "sample");
    col_force = column_index(fields, n_fields, "force");
    col_trial = column_index(fields, n_fields, "trial");
    if (col_incision < 0 || col_sample < 0 || col_force < 0 || (trial != NULL && col_trial < 0)) {
        snprintf(error, error_cap, "%s: header needs columns incision,sample,force%s", path,
                 trial != NULL ? ",trial" : "");
        fclose(file);
        return -1;
    }
    while (fgets(line, sizeof line, file) != NULL) {
        char *end = NULL;
        script_row_t row;
        ++line_no;
        n_fields = split_csv(line, fields);
        if (n_fields == 1 && fields[0][0] == '\0') {
            continue;
        }
        if (n_fields <= col_incision || n_fields <= col_sample || n_fields <= col_force ||
            (trial != NULL && n_fields <= col_trial)) {
            snprintf(error, error_cap, "%s:%zu: missing columns", path, line_no);
            free(rows);
            fclose(file);
            return -1;
        }
        if (trial != NULL && strcmp(fields[col_trial], trial) != 0) {
            continue;
        }
        row.incision = strtol(fields[col_incision], &end, 10);
        row.sample = strtol(fields[col_sample], &end, 10);
        row.force = strtod(fields[col_force], &end) * scale;
        if (end == fields[col_force] || !isfinite(row.force)) {
            snprintf(error, error_cap, "%s:%zu: force is not a number", path, line_no);
            free(rows);
            fclose(file);
            return -1;
        }
        if (n_rows == 0 || row.incision != last_incision) {
            ++incisions;
            last_incision = row.incision;
        }
        row.order = incisions;
        if (n_rows == cap) {
            script_row_t *grown;
            cap = cap ? cap * 2u : 1024u;
            grown = realloc(rows, cap * sizeof *rows);
            if (grown == NULL) {
                free(rows);
                fclose(file);
                snprintf(error, error_cap, "out of memory");
                return -1;
            }
            rows = grown;
        }
        rows[n_rows++] = row;
    }
    fclose(file);
    if (n_rows == 0) {
        snprintf(error, error_cap, "%s: no rows%s%s", path, trial ? " for trial " : "",
                 trial ? trial : "");
        free(rows);
        return -1;
    }
    qsort(rows, n_rows, sizeof *rows, compare_rows);
    result = build_timeline(script, rows, n_rows, incisions, rate_hz, pause_s);
    free(rows);
    if (result != 0) {
        snprintf(error, error_cap, "out of memory");
    }
    return result;
}

int force_script_synthetic(force_script_t *script, size_t incisions, double rate_hz,
                           double pause_s, rng_t *rng)
{
    size_t per_incision = (size_t)lround(4.0 * rate_hz);
    size_t n_rows = incisions * per_incision;
    script_row_t *rows = calloc(n_rows > 0 ? n_rows : 1u, sizeof *rows);
    size_t i, k;
    int result;

    memset(script, 0, sizeof *script);
    if (rows == NULL) {
        return -1;
    }
    for (i = 0; i < incisions; ++i) {
        double peak = 1.5 + 2.0 * rng_uniform(rng);
        for (k = 0; k < per_incision; ++k) {
            double u = (double)k / (double)per_incision;
            script_row_t *row = &rows[i * per_incision + k];
            row->incision = (long)i + 1;
            row->sample = (long)k;
            row->order = i + 1u;
            /* fast onset, plateau while cutting, release */
            row->force = peak * pow(sin(3.141592653589793 * u), 0.6);
        }
    }
    result = build_timeline(script, rows, n_rows, incisions, rate_hz, pause_s);
    free(rows);
    return result;
}

double force_script_at(const force_script_t *script, double pos)
{
    size_t i;
    double frac;

    if (pos < 0.0 || script->length == 0 || pos > (double)(script->length - 1u)) {
        return 0.0;
    }
    i = (size_t)pos;
    frac = pos - (double)i;
    if (frac == 0.0 || i + 1u >= script->length) {
        return script->force[i];
    }
    return script->force[i] * (1.0 - frac) + script->force[i + 1u] * frac;
}

void force_script_free(force_script_t *script)
{
    free(script->force);
    script->force = NULL;
    script->length = 0;
}
