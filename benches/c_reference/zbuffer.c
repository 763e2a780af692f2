/*
 * A plain scalar z-buffer rasteriser: the yardstick `scripts/c_reference.sh` measures the
 * CPU renderer against (issue 15, item 4). It reads a case written by
 * `cargo run --release --example reference_case`, renders every hypothesis into its own
 * depth crop, and prints hypotheses per second and the number of object pixels drawn.
 *
 * What it does is what a straightforward rasteriser does: per hypothesis, transform and
 * project the vertices, then per front-facing triangle test every pixel centre of its
 * bounding box against the three edge functions and keep the largest 1/z (linear in the
 * image), the inner loop branch-free so that the compiler can vectorise it. Hypotheses in
 * parallel with OpenMP. No blocks, no culling groups, no SIMD beyond what the compiler
 * finds on its own.
 *
 * Build: gcc -O3 -march=native -fopenmp zbuffer.c -o zbuffer -lm
 * Run:   OMP_NUM_THREADS=2 ./zbuffer CASE.txt [SECONDS]
 */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NEAR_M 0.01f

typedef struct {
    int crop, n, vertices, triangles;
    float fx, fy, cx, cy;
    float *position; /* vertices x 3, object frame, metres */
    int *index;      /* triangles x 3, counter-clockwise seen from outside */
    float *pose;     /* n x 7: quaternion x y z w, translation x y z */
} Case;

static int read_case(const char *path, Case *c) {
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "%s: cannot open\n", path);
        return 0;
    }
    int ok = fscanf(f, "%d %d %f %f %f %f %d %d", &c->crop, &c->n, &c->fx, &c->fy, &c->cx,
                    &c->cy, &c->vertices, &c->triangles) == 8;
    if (!ok || c->crop <= 0 || c->n <= 0 || c->vertices <= 0 || c->triangles <= 0) {
        fprintf(stderr, "%s: bad header\n", path);
        fclose(f);
        return 0;
    }
    c->position = malloc(sizeof(float) * 3 * c->vertices);
    c->index = malloc(sizeof(int) * 3 * c->triangles);
    c->pose = malloc(sizeof(float) * 7 * c->n);
    for (int i = 0; ok && i < 3 * c->vertices; i++) ok = fscanf(f, "%f", &c->position[i]) == 1;
    for (int i = 0; ok && i < 3 * c->triangles; i++) {
        ok = fscanf(f, "%d", &c->index[i]) == 1 && c->index[i] >= 0 && c->index[i] < c->vertices;
    }
    for (int i = 0; ok && i < 7 * c->n; i++) ok = fscanf(f, "%f", &c->pose[i]) == 1;
    fclose(f);
    if (!ok) fprintf(stderr, "%s: truncated or bad body\n", path);
    return ok;
}

/* Renders hypothesis `i` into `depth` (crop x crop, metres, 0 where absent), using
 * `inv_z` (the z-buffer) and `screen` (vertices x 3: u, v, 1/z) as scratch. */
static void render_one(const Case *c, int i, float *depth, float *inv_z, float *screen) {
    const float *q = &c->pose[7 * i];
    float x = q[0], y = q[1], z = q[2], w = q[3];
    float r[9] = {
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
        2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y),
    };
    const float *t = &q[4];
    int s = c->crop;
    for (int v = 0; v < c->vertices; v++) {
        const float *p = &c->position[3 * v];
        float px = r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + t[0];
        float py = r[3] * p[0] + r[4] * p[1] + r[5] * p[2] + t[1];
        float pz = r[6] * p[0] + r[7] * p[1] + r[8] * p[2] + t[2];
        screen[3 * v] = c->fx * px / pz + c->cx;
        screen[3 * v + 1] = c->fy * py / pz + c->cy;
        screen[3 * v + 2] = pz > NEAR_M ? 1.0f / pz : -1.0f;
    }
    memset(inv_z, 0, sizeof(float) * s * s);
    for (int k = 0; k < c->triangles; k++) {
        const float *a = &screen[3 * c->index[3 * k]];
        const float *b = &screen[3 * c->index[3 * k + 1]];
        const float *d = &screen[3 * c->index[3 * k + 2]];
        if (a[2] <= 0 || b[2] <= 0 || d[2] <= 0) continue;
        float area = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0]);
        /* Front faces wind clockwise in pixel coordinates (y down): negative area. */
        if (!(area < 0)) continue;
        float minx = fminf(a[0], fminf(b[0], d[0])), maxx = fmaxf(a[0], fmaxf(b[0], d[0]));
        float miny = fminf(a[1], fminf(b[1], d[1])), maxy = fmaxf(a[1], fmaxf(b[1], d[1]));
        int x0 = (int)fmaxf(0, ceilf(minx)), x1 = (int)fminf(s - 1, floorf(maxx));
        int y0 = (int)fmaxf(0, ceilf(miny)), y1 = (int)fminf(s - 1, floorf(maxy));
        /* Each barycentric weight as a plane over the image, w = A x + B y + C. */
        float inv_area = 1.0f / area;
        float aa = -(d[1] - b[1]) * inv_area, ba = (d[0] - b[0]) * inv_area;
        float ca = -(aa * b[0] + ba * b[1]);
        float ab = -(a[1] - d[1]) * inv_area, bb = (a[0] - d[0]) * inv_area;
        float cb = -(ab * d[0] + bb * d[1]);
        for (int py = y0; py <= y1; py++) {
            float *row = &inv_z[py * s];
            float ra = ba * py + ca, rb = bb * py + cb;
            /* Branch-free, so that the compiler can vectorise it. */
            for (int px = x0; px <= x1; px++) {
                float wa = aa * px + ra, wb = ab * px + rb, wc = 1.0f - wa - wb;
                float iz = wa * a[2] + wb * b[2] + wc * d[2];
                int inside = (wa >= 0) & (wb >= 0) & (wc >= 0) & (iz > row[px]);
                row[px] = inside ? iz : row[px];
            }
        }
    }
    for (int p = 0; p < s * s; p++) depth[p] = inv_z[p] > 0 ? 1.0f / inv_z[p] : 0.0f;
}

static int compare_doubles(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s CASE.txt [SECONDS]\n", argv[0]);
        return 2;
    }
    Case c;
    if (!read_case(argv[1], &c)) return 1;
    double seconds = argc > 2 ? atof(argv[2]) : 2.0;
    size_t pixels = (size_t)c.crop * c.crop;
    float *depth = malloc(sizeof(float) * pixels * c.n);
    /* The median time of a whole batch, over batches for about SECONDS (as
     * `beliefscope bench` takes the median, which a busy moment of the machine moves
     * least). */
    int capacity = 1 << 20, rounds = 0;
    double *round_s = malloc(sizeof(double) * capacity);
    double start = omp_get_wtime();
    do {
        double t0 = omp_get_wtime();
#pragma omp parallel
        {
            float *inv_z = malloc(sizeof(float) * pixels);
            float *screen = malloc(sizeof(float) * 3 * c.vertices);
#pragma omp for schedule(dynamic, 4)
            for (int i = 0; i < c.n; i++) render_one(&c, i, &depth[i * pixels], inv_z, screen);
            free(inv_z);
            free(screen);
        }
        round_s[rounds++] = omp_get_wtime() - t0;
    } while (omp_get_wtime() - start < seconds && rounds < capacity);
    qsort(round_s, rounds, sizeof(double), compare_doubles);
    double median_s = round_s[rounds / 2];
    long drawn = 0;
    for (size_t p = 0; p < pixels * c.n; p++) drawn += depth[p] > 0;
    printf("c z-buffer: crop %d, %d hypotheses, %d triangles, %d threads: %.0f hypotheses/s, "
           "%ld object pixels\n",
           c.crop, c.n, c.triangles, omp_get_max_threads(), c.n / median_s, drawn);
    return 0;
}
