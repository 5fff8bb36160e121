/* WIDE_CLONES: the attribute that compiles a kernel twice on x86-64 Linux with GCC, for AVX2 and
 * for the baseline, the loader picking the one the CPU runs (an ifunc); empty elsewhere. Wider
 * vectors compute more entries at once; ISO C (-std=c11) contracts no FMA and reorders no sum,
 * so both clones give the same bits. Shared by _cbf_rows.c and _gi_qp.c. */
#ifndef BLINDGRASP_WIDE_CLONES_H
#define BLINDGRASP_WIDE_CLONES_H
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define WIDE_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define WIDE_CLONES
#endif
#endif
