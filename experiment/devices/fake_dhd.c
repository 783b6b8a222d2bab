/* A fake of the Force Dimension SDK's libdhd, for navstudy's tests and bench (no device, no SDK).
 *
 * It exports the dhd functions experiment/devices/omega6.py binds, with a virtual handle that stays
 * where it is put, and fake_* functions to put it somewhere, make it fail and see what was rendered.
 * Environment (read by dhdOpen, for a fake used by another process): FAKE_DHD_POSITION="x,y,z",
 * FAKE_DHD_FAIL_AFTER=n (dhdGetPosition fails after n calls), FAKE_DHD_NAN_AFTER=n (the position is NaN
 * after n calls), FAKE_DHD_DEVICES=n (devices connected, default 1), FAKE_DHD_LOG=path (on close and at
 * process exit: "calls max_norm fx fy fz enabled open").
 * Build: cc -shared -fPIC -O2 -o libdhd_fake.so fake_dhd.c -lpthread -lm
 */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static int is_open = 0, enabled = 0, gravity = 0;
static double pos[3] = {0.0, 0.0, 0.0}, force[3] = {0.0, 0.0, 0.0}, max_norm = 0.0, cap = -1.0;
static double zero_since = -1.0;
static unsigned int buttons = 0;
static long reads = 0, fail_after = -1, nan_after = -1, calls = 0;
static const char *last_error = "no error";

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static long env_long(const char *name, long dflt) {
    const char *v = getenv(name);
    return v ? atol(v) : dflt;
}

static void write_log(void) {
    const char *path = getenv("FAKE_DHD_LOG");
    if (!path) return;
    FILE *f = fopen(path, "w");
    if (!f) return;
    fprintf(f, "%ld %.17g %.17g %.17g %.17g %d %d\n", calls, max_norm, force[0], force[1], force[2], enabled, is_open);
    fclose(f);
}

__attribute__((destructor)) static void at_exit(void) { write_log(); }

int dhdGetDeviceCount(void) { return (int)env_long("FAKE_DHD_DEVICES", 1); }
const char *dhdGetSystemName(char id) { (void)id; return "fake omega.6"; }
const char *dhdErrorGetLastStr(void) { return last_error; }
double dhdGetTime(void) { return now(); }

int dhdOpen(void) {
    pthread_mutex_lock(&mu);
    const char *p = getenv("FAKE_DHD_POSITION");
    if (p) sscanf(p, "%lf,%lf,%lf", &pos[0], &pos[1], &pos[2]);
    fail_after = env_long("FAKE_DHD_FAIL_AFTER", fail_after);
    nan_after = env_long("FAKE_DHD_NAN_AFTER", nan_after);
    int ok = dhdGetDeviceCount() > 0;
    if (ok) { is_open = 1; reads = 0; } else last_error = "no device found";
    pthread_mutex_unlock(&mu);
    return ok ? 0 : -1;
}

int dhdClose(char id) {
    (void)id;
    pthread_mutex_lock(&mu);
    is_open = 0;
    write_log();
    pthread_mutex_unlock(&mu);
    return 0;
}

int dhdGetPosition(double *x, double *y, double *z, char id) {
    (void)id;
    pthread_mutex_lock(&mu);
    int rc = 0;
    reads++;
    if (!is_open) { last_error = "device not open"; rc = -1; }
    else if (fail_after >= 0 && reads > fail_after) { last_error = "communication error (fake: USB unplugged)"; rc = -1; }
    else if (nan_after >= 0 && reads > nan_after) { *x = NAN; *y = pos[1]; *z = pos[2]; }
    else { *x = pos[0]; *y = pos[1]; *z = pos[2]; }
    pthread_mutex_unlock(&mu);
    return rc;
}

unsigned int dhdGetButtonMask(char id) { (void)id; return buttons; }

int dhdSetForce(double fx, double fy, double fz, char id) {
    (void)id;
    pthread_mutex_lock(&mu);
    int rc = 0;
    if (!is_open) { last_error = "device not open"; rc = -1; }
    else {
        double n = sqrt(fx * fx + fy * fy + fz * fz);
        calls++;
        if (!(n <= max_norm)) max_norm = n; /* NaN too */
        if (n == 0.0 && (force[0] != 0.0 || force[1] != 0.0 || force[2] != 0.0)) zero_since = now();
        if (n != 0.0) zero_since = -1.0;
        force[0] = fx; force[1] = fy; force[2] = fz;
    }
    pthread_mutex_unlock(&mu);
    return rc;
}

int dhdEnableForce(unsigned char val, char id) { (void)id; enabled = val; return is_open ? 0 : -1; }
int dhdSetGravityCompensation(int val, char id) { (void)id; gravity = val; return is_open ? 0 : -1; }
int dhdSetMaxForce(double f, char id) { (void)id; cap = f; return 0; }

/* the fake's own controls */
void fake_set_position(double x, double y, double z) {
    pthread_mutex_lock(&mu); pos[0] = x; pos[1] = y; pos[2] = z; pthread_mutex_unlock(&mu);
}
void fake_set_buttons(unsigned int mask) { buttons = mask; }
void fake_fail_after(long n) { fail_after = n; }
void fake_nan_after(long n) { nan_after = n; }
int fake_last_force(double *out) {
    pthread_mutex_lock(&mu);
    out[0] = force[0]; out[1] = force[1]; out[2] = force[2];
    int e = enabled;
    pthread_mutex_unlock(&mu);
    return e;
}
double fake_max_norm(void) { return max_norm; }
long fake_calls(void) { return calls; }
double fake_zero_since(void) { return zero_since; }
double fake_cap(void) { return cap; }
int fake_is_open(void) { return is_open; }
int fake_gravity(void) { return gravity; }
void fake_reset(void) {
    pthread_mutex_lock(&mu);
    is_open = enabled = gravity = 0; buttons = 0; reads = calls = 0; fail_after = nan_after = -1;
    pos[0] = pos[1] = pos[2] = 0.0; force[0] = force[1] = force[2] = 0.0; max_norm = 0.0; cap = -1.0;
    zero_since = -1.0; last_error = "no error";
    pthread_mutex_unlock(&mu);
}
