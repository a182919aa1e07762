/* MCAP message records of rows of JSON messages spliced from orjson's text
 * (hapto_sim.logs.splice, the session recorder's observation topics, a second's rows at once).
 *
 * The text is orjson's of [block 0, ..., block F-1, stamps]: each block a field's rows,
 * [[row 0],[row 1],...], each row the field's numbers (or true/false) without brackets inside;
 * the stamps the rows' times [ns] as integers. A message of topic j is its constants and
 * pieces in turn: c0, the row's stamp, c1, the row of its first field's block, c2, ..., the
 * last constant. Each record is MCAP's Message: opcode 0x05, record length (u64), channel id
 * (u16), sequence (u32), log and publish time (u64, both the row's ns), the payload; all
 * little-endian. Rows in order, each row's topics in order; offsets[i*k + j] is where the
 * record starts (base + its position). The Python reference (splice.records_reference) does
 * the same with bytes.split, % and struct, and tests/test_log_encoding.py checks both give
 * the same bytes.
 *
 * C99, no CPython API; loaded with ctypes. Any change to the arguments below must bump
 * HAPTO_SPLICE_LAYOUT (the loader refuses another one).
 */

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

#define HAPTO_SPLICE_LAYOUT 1
#define HEAD 31 /* opcode 1, length 8, channel 2, sequence 4, log time 8, publish time 8 */

HAPTO_API int hapto_splice_layout(void) { return HAPTO_SPLICE_LAYOUT; }

static void put_le(char *out, uint64_t v, int bytes) {
  for (int b = 0; b < bytes; ++b) out[b] = (char)((v >> (8 * b)) & 0xff);
}

/* The span of the next item up to (not including) one of the stops, from *pos. */
static int64_t scan(const char *text, int64_t len, int64_t pos, char stop1, char stop2) {
  while (pos < len && text[pos] != stop1 && text[pos] != stop2) ++pos;
  return pos;
}

/* Bytes written to out, or -1 (the text is not laid out as above) or -2 (out is too small).
 * pieces: 2 * (nblocks * m + m) int64 (each piece's start and length). */
HAPTO_API int64_t hapto_splice(const char *text, int64_t len, int64_t m, int64_t nblocks,
                               int64_t k, const int64_t *nfields, const int64_t *field_block,
                               const char *consts, const int64_t *const_at, const int64_t *cids,
                               const int64_t *seq0, const int64_t *ns, int64_t base, char *out,
                               int64_t cap, int64_t *offsets, int64_t *pieces) {
  int64_t pos = 0;
  if (m < 1 || len < 2 || text[pos++] != '[') return -1;
  for (int64_t b = 0; b < nblocks; ++b) {
    if (pos >= len || text[pos++] != '[') return -1;
    for (int64_t r = 0; r < m; ++r) {
      if (pos >= len || text[pos++] != '[') return -1;
      int64_t end = scan(text, len, pos, ']', ']');
      if (end >= len) return -1;
      pieces[2 * (b * m + r)] = pos;
      pieces[2 * (b * m + r) + 1] = end - pos;
      pos = end + 1;
      if (pos >= len || text[pos++] != (r + 1 < m ? ',' : ']')) return -1;
    }
    if (pos >= len || text[pos++] != ',') return -1;
  }
  if (pos >= len || text[pos++] != '[') return -1;
  int64_t *stamps = pieces + 2 * nblocks * m;
  for (int64_t r = 0; r < m; ++r) {
    int64_t end = scan(text, len, pos, ',', ']');
    if (end >= len || text[end] != (r + 1 < m ? ',' : ']')) return -1;
    stamps[2 * r] = pos;
    stamps[2 * r + 1] = end - pos;
    pos = end + 1;
  }
  if (pos != len - 1 || text[pos] != ']') return -1;

  int64_t o = 0;
  for (int64_t r = 0; r < m; ++r) {
    int64_t c = 0, f = 0; /* the topic's first constant and field */
    for (int64_t j = 0; j < k; ++j) {
      int64_t n = nfields[j];
      int64_t size = stamps[2 * r + 1];
      for (int64_t i = 0; i <= n + 1; ++i) size += const_at[c + i + 1] - const_at[c + i];
      for (int64_t i = 0; i < n; ++i) size += pieces[2 * (field_block[f + i] * m + r) + 1];
      if (o + HEAD + size > cap) return -2;
      offsets[r * k + j] = base + o;
      out[o] = 0x05;
      put_le(out + o + 1, (uint64_t)(size + 22), 8);
      put_le(out + o + 9, (uint64_t)cids[j], 2);
      put_le(out + o + 11, (uint64_t)(seq0[j] + r), 4);
      put_le(out + o + 15, (uint64_t)ns[r], 8);
      put_le(out + o + 23, (uint64_t)ns[r], 8);
      o += HEAD;
      for (int64_t i = 0; i <= n + 1; ++i) {
        int64_t a = const_at[c + i], w = const_at[c + i + 1] - a;
        memcpy(out + o, consts + a, (size_t)w);
        o += w;
        if (i == 0) {
          memcpy(out + o, text + stamps[2 * r], (size_t)stamps[2 * r + 1]);
          o += stamps[2 * r + 1];
        } else if (i <= n) {
          const int64_t *p = pieces + 2 * (field_block[f + i - 1] * m + r);
          memcpy(out + o, text + p[0], (size_t)p[1]);
          o += p[1];
        }
      }
      c += n + 2;
      f += n;
    }
  }
  return o;
}
