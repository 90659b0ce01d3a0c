/* The peer of exohal's real-time runner: a plain loop of absolute
 * clock_nanosleep deadlines on CLOCK_MONOTONIC, optionally SCHED_FIFO and
 * mlockall, printing the wake-up lateness p50, p99 and max in microseconds.
 * Usage: c_loop RATE_HZ SECONDS [fifo] */
#define _GNU_SOURCE
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <time.h>

static int cmp(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

static long long now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

int main(int argc, char **argv) {
    double rate = argc > 1 ? atof(argv[1]) : 1000.0;
    double seconds = argc > 2 ? atof(argv[2]) : 5.0;
    if (argc > 3) {
        struct sched_param p = {.sched_priority = 80};
        if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) fprintf(stderr, "SCHED_FIFO refused\n");
        if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) fprintf(stderr, "mlockall refused\n");
    }
    long long period = (long long)(1e9 / rate);
    long n = (long)(rate * seconds);
    long long *late = malloc(sizeof(long long) * n);
    long long start = now_ns();
    for (long k = 0; k < n; k++) {
        long long deadline = start + k * period;
        struct timespec t = {.tv_sec = deadline / 1000000000LL, .tv_nsec = deadline % 1000000000LL};
        while (now_ns() < deadline) clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL);
        late[k] = now_ns() - deadline;
    }
    qsort(late, n, sizeof(long long), cmp);
    printf("%.1f %.1f %.1f\n", late[n / 2] / 1e3, late[(long)((n - 1) * 0.99 + 0.5)] / 1e3, late[n - 1] / 1e3);
    return 0;
}
