/* Threads that use rsmt and exit, as an engine's worker pool does: every stepping call from
 * threads that then end, a pool that churns (50 threads created, used and ended), batches on
 * several threads, a batch job's parts on a pool of four, and the whole library destroyed
 * afterwards. Run plainly, under valgrind and
 * under AddressSanitizer (tests/native/c_harness.rs). Bundle: argv[1]. POSIX threads; includes rsmt.h.
 * Prints "N passed, M failed"; exits 0 only when nothing failed. */
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rsmt.h"

#define CHARS 6
#define CHURN 50

static int passed = 0, failed = 0;
static pthread_mutex_t count_lock = PTHREAD_MUTEX_INITIALIZER;

static void record(int ok, const char *what, int line) {
    pthread_mutex_lock(&count_lock);
    if (ok) {
        passed++;
    } else {
        char buf[1024];
        size_t needed = 0;
        buf[0] = 0;
        rsmt_last_error(buf, sizeof buf, &needed);
        failed++;
        printf("FAILED line %d: %s\n    (last error: %s)\n", line, what, buf);
    }
    pthread_mutex_unlock(&count_lock);
}
#define CHECK(c) record((c) != 0, #c, __LINE__)
#define OK(call) CHECK((call) == RSMT_STATUS_OK)

static rsmt_model model;
static size_t N;

static rsmt_character make(uint64_t seed) {
    rsmt_character c = 0;
    rsmt_character_desc d;
    memset(&d, 0, sizeof d);
    d.struct_size = (uint32_t)sizeof d;
    rsmt_character_desc_default(&d);
    d.seed = seed;
    OK(rsmt_create_character(model, &d, &c));
    return c;
}

/* A target 1 m ahead of the character's current pose. */
static void retarget(rsmt_character c, float seconds) {
    float *p = (float *)calloc(N, sizeof(float));
    rsmt_target_desc t;
    OK(rsmt_get_pose(c, p, N));
    p[2] += 1.0f;
    memset(&t, 0, sizeof t);
    t.struct_size = (uint32_t)sizeof t;
    rsmt_target_desc_default(&t);
    t.target = p;
    t.pose_floats = (uint32_t)N;
    t.seconds = seconds;
    OK(rsmt_set_target(c, &t));
    free(p);
}

typedef struct {
    rsmt_character chars[CHARS];
    int which; /* which stepping calls this thread makes */
} job;

/* Every stepping call, each with a fresh target so that the networks run. */
static void *worker(void *arg) {
    job *j = (job *)arg;
    float *out = (float *)calloc(N * CHARS, sizeof(float));
    rsmt_status st[CHARS];
    uint32_t flags[CHARS];
    for (int k = 0; k < CHARS; k++) retarget(j->chars[k], 0.5f);
    switch (j->which % 4) {
    case 0:
        for (int f = 0; f < 5; f++)
            OK(rsmt_step_batch(j->chars, CHARS, out, N, flags, st));
        break;
    case 1:
        for (int k = 0; k < CHARS; k++) OK(rsmt_prepare_target(j->chars[k]));
        for (int k = 0; k < CHARS; k++) OK(rsmt_step(j->chars[k], out, N, NULL));
        break;
    case 2:
        OK(rsmt_prepare_batch(j->chars, CHARS, st));
        for (int k = 0; k < CHARS; k++) OK(rsmt_advance(j->chars[k], 0.1f, out, N, NULL));
        break;
    default:
        OK(rsmt_prepare_batch(j->chars, CHARS, NULL));
        OK(rsmt_step_batch(j->chars, CHARS, out, N, NULL, NULL));
        for (int k = 0; k < CHARS; k++) OK(rsmt_step(j->chars[k], out, N, NULL));
        break;
    }
    free(out);
    return NULL;
}

static void run_threads(job *jobs, int count) {
    pthread_t *t = (pthread_t *)malloc(sizeof(pthread_t) * (size_t)count);
    for (int i = 0; i < count; i++) CHECK(pthread_create(&t[i], NULL, worker, &jobs[i]) == 0);
    for (int i = 0; i < count; i++) CHECK(pthread_join(t[i], NULL) == 0);
    free(t);
}

/* A batch job's parts, taken one by one from a shared counter by a pool of threads: an
 * engine's parallel-for. */
typedef struct {
    rsmt_batch_job handle;
    uint32_t parts, next;
    pthread_mutex_t lock;
} part_queue;

static void *part_worker(void *arg) {
    part_queue *q = (part_queue *)arg;
    for (;;) {
        uint32_t i;
        pthread_mutex_lock(&q->lock);
        i = q->next++;
        pthread_mutex_unlock(&q->lock);
        if (i >= q->parts) break;
        OK(rsmt_run_job_part(q->handle, i));
    }
    return NULL;
}

/* 80 characters stepped through a job on four threads, against a twin crowd through
 * rsmt_step_batch: the same bytes, frame after frame (re-targets on the first frame). */
static void test_job_on_threads(void) {
    enum { K = 80, WORKERS = 4 };
    rsmt_character serial[K], jobbed[K];
    float *a = (float *)calloc(K * N, sizeof(float));
    float *b = (float *)calloc(K * N, sizeof(float));
    uint32_t fa[K], fb[K], most = 0;
    pthread_t t[WORKERS];
    part_queue q;
    int same = 1;
    memset(&q, 0, sizeof q);
    pthread_mutex_init(&q.lock, NULL);
    OK(rsmt_create_batch_job(&q.handle));
    for (int k = 0; k < K; k++) {
        serial[k] = make((uint64_t)(200 + k));
        jobbed[k] = make((uint64_t)(200 + k));
        retarget(serial[k], 1.5f);
        retarget(jobbed[k], 1.5f);
    }
    for (int f = 0; f < 6; f++) {
        OK(rsmt_step_batch(serial, K, a, N, fa, NULL));
        OK(rsmt_prepare_step_job(q.handle, jobbed, K, N, &q.parts));
        q.next = 0;
        if (q.parts > most) most = q.parts;
        for (int w = 0; w < WORKERS; w++) CHECK(pthread_create(&t[w], NULL, part_worker, &q) == 0);
        for (int w = 0; w < WORKERS; w++) CHECK(pthread_join(t[w], NULL) == 0);
        OK(rsmt_finish_job(q.handle, b, fb, NULL));
        same = same && memcmp(a, b, K * N * sizeof(float)) == 0 && memcmp(fa, fb, sizeof fa) == 0;
    }
    CHECK(same && most >= 2);
    OK(rsmt_destroy_batch_job(q.handle));
    for (int k = 0; k < K; k++) {
        OK(rsmt_destroy_character(serial[k]));
        OK(rsmt_destroy_character(jobbed[k]));
    }
    pthread_mutex_destroy(&q.lock);
    free(a);
    free(b);
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "tests/fixtures/tiny.rsmt";
    rsmt_model_info info;
    job jobs[4];
    if (rsmt_load_model(path, &model) != RSMT_STATUS_OK) {
        printf("cannot load %s\n0 passed, 1 failed\n", path);
        return 1;
    }
    memset(&info, 0, sizeof info);
    info.struct_size = (uint32_t)sizeof info;
    OK(rsmt_get_model_info(model, &info));
    N = info.pose_floats;

    /* One thread that batches five times and returns (the process must live on). */
    for (int k = 0; k < CHARS; k++) jobs[0].chars[k] = make((uint64_t)k);
    jobs[0].which = 0;
    run_threads(jobs, 1);

    /* Four threads at once, each using other calls on its own characters, then ending. */
    for (int i = 1; i < 4; i++)
        for (int k = 0; k < CHARS; k++) jobs[i].chars[k] = make((uint64_t)(10 * i + k));
    for (int i = 0; i < 4; i++) jobs[i].which = i;
    run_threads(jobs, 4);

    /* A pool that churns: 50 threads, two at a time, each created, used and ended. */
    for (int r = 0; r < CHURN / 2; r++) {
        jobs[0].which = r;
        jobs[1].which = r + 1;
        run_threads(jobs, 2);
    }

    test_job_on_threads();

    /* Destroy everything: the batch engines go with the model, whatever thread built them. */
    for (int i = 0; i < 4; i++)
        for (int k = 0; k < CHARS; k++) OK(rsmt_destroy_character(jobs[i].chars[k]));
    OK(rsmt_destroy_model(model));
    OK(rsmt_load_model(path, &model));
    for (int k = 0; k < CHARS; k++) jobs[0].chars[k] = make((uint64_t)k);
    jobs[0].which = 0;
    run_threads(jobs, 1);
    OK(rsmt_destroy_all());
    printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
