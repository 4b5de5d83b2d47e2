/*
 * alc_codec.c: the C99 codec of the ALC controller protocol, version 3; see alc_codec.h.
 * Only string.h and stdint.h; no allocation.
 */
#include "alc_codec.h"

/* ---- checksums ---- */

uint32_t alc_crc32c(const uint8_t *bytes, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    int bit;
    for (i = 0; i < n; i++) {
        crc ^= bytes[i];
        for (bit = 0; bit < 8; bit++)
            crc = (crc & 1u) ? (crc >> 1) ^ 0x82F63B78u : crc >> 1;
    }
    return crc ^ 0xFFFFFFFFu;
}

static uint64_t rd64(const uint8_t *p)
{
    uint64_t v = 0;
    int i;
    for (i = 7; i >= 0; i--)
        v = (v << 8) | p[i];
    return v;
}

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

#define ROTL(x, b) (uint64_t)(((x) << (b)) | ((x) >> (64 - (b))))
#define SIPROUND                                                                                   \
    do {                                                                                           \
        v0 += v1; v1 = ROTL(v1, 13); v1 ^= v0; v0 = ROTL(v0, 32);                                  \
        v2 += v3; v3 = ROTL(v3, 16); v3 ^= v2;                                                     \
        v0 += v3; v3 = ROTL(v3, 21); v3 ^= v0;                                                     \
        v2 += v1; v1 = ROTL(v1, 17); v1 ^= v2; v2 = ROTL(v2, 32);                                  \
    } while (0)

uint64_t alc_siphash24(const uint8_t key[16], const uint8_t *bytes, size_t n)
{
    uint64_t k0 = rd64(key), k1 = rd64(key + 8);
    uint64_t v0 = k0 ^ 0x736f6d6570736575ull, v1 = k1 ^ 0x646f72616e646f6dull;
    uint64_t v2 = k0 ^ 0x6c7967656e657261ull, v3 = k1 ^ 0x7465646279746573ull;
    uint64_t m;
    uint8_t last[8];
    size_t i, whole = n - n % 8;
    for (i = 0; i < whole; i += 8) {
        m = rd64(bytes + i);
        v3 ^= m;
        SIPROUND;
        SIPROUND;
        v0 ^= m;
    }
    memset(last, 0, sizeof last);
    memcpy(last, bytes + whole, n - whole);
    last[7] = (uint8_t)n;
    m = rd64(last);
    v3 ^= m;
    SIPROUND;
    SIPROUND;
    v0 ^= m;
    v2 ^= 0xFF;
    SIPROUND;
    SIPROUND;
    SIPROUND;
    SIPROUND;
    return v0 ^ v1 ^ v2 ^ v3;
}

/* ---- writer ---- */

typedef struct {
    uint8_t *p;
    size_t len, cap;
    int overflow;
} writer;

static void put(writer *w, const void *src, size_t n)
{
    if (w->overflow || n > w->cap - w->len) {
        w->overflow = 1;
        return;
    }
    memcpy(w->p + w->len, src, n);
    w->len += n;
}

static void put_uint(writer *w, uint64_t v, int bytes)
{
    uint8_t b[8];
    int i;
    for (i = 0; i < bytes; i++)
        b[i] = (uint8_t)(v >> (8 * i));
    put(w, b, (size_t)bytes);
}

#define PUT8(w, v) put_uint(w, (uint64_t)(v), 1)
#define PUT16(w, v) put_uint(w, (uint64_t)(v), 2)
#define PUT32(w, v) put_uint(w, (uint64_t)(v), 4)
#define PUT64(w, v) put_uint(w, (uint64_t)(v), 8)

static void put_f64(writer *w, double d)
{
    uint64_t bits;
    memcpy(&bits, &d, 8);
    PUT64(w, bits);
}

static void put_text(writer *w, const char *s, uint8_t len)
{
    PUT8(w, len);
    put(w, s, len);
}

/* ---- reader ---- */

typedef struct {
    const uint8_t *p;
    size_t len, pos;
    int bad;
} reader;

static uint64_t get_uint(reader *r, int bytes)
{
    uint64_t v = 0;
    int i;
    if (r->bad || (size_t)bytes > r->len - r->pos) {
        r->bad = 1;
        return 0;
    }
    for (i = bytes - 1; i >= 0; i--)
        v = (v << 8) | r->p[r->pos + (size_t)i];
    r->pos += (size_t)bytes;
    return v;
}

static double get_f64(reader *r)
{
    uint64_t bits = get_uint(r, 8);
    double d;
    memcpy(&d, &bits, 8);
    return d;
}

static uint8_t get_bool(reader *r)
{
    uint8_t b = (uint8_t)get_uint(r, 1);
    if (b > 1)
        r->bad = 1;
    return b;
}

/* Whether n bytes are well-formed UTF-8 (no overlongs, surrogates or code points above
   U+10FFFF), as Rust's str::from_utf8 requires. */
static int utf8_ok(const uint8_t *s, size_t n)
{
    size_t i = 0, k, more;
    uint32_t cp, min;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) {
            i++;
            continue;
        } else if ((c & 0xE0) == 0xC0) {
            more = 1, cp = c & 0x1F, min = 0x80;
        } else if ((c & 0xF0) == 0xE0) {
            more = 2, cp = c & 0x0F, min = 0x800;
        } else if ((c & 0xF8) == 0xF0) {
            more = 3, cp = c & 0x07, min = 0x10000;
        } else {
            return 0;
        }
        if (more > n - i - 1)
            return 0;
        for (k = 1; k <= more; k++) {
            if ((s[i + k] & 0xC0) != 0x80)
                return 0;
            cp = (cp << 6) | (s[i + k] & 0x3F);
        }
        if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
            return 0;
        i += more + 1;
    }
    return 1;
}

static void get_text(reader *r, char *out, uint8_t *out_len, size_t max)
{
    size_t n = (size_t)get_uint(r, 1);
    if (r->bad || n > max || n > r->len - r->pos || !utf8_ok(r->p + r->pos, n)) {
        r->bad = 1;
        return;
    }
    memcpy(out, r->p + r->pos, n);
    *out_len = (uint8_t)n;
    r->pos += n;
}

/* ---- commands ---- */

static int float_params(uint8_t kind)
{
    switch (kind) {
    case ALC_SET_FREQUENCY: return 1;
    case ALC_EXCITATION: return 3;
    case ALC_CANCELLATION: return 2;
    default: return 0;
    }
}

static int put_command(writer *w, const alc_command *c)
{
    int i;
    if (c->kind < ALC_LEVITATE || c->kind > ALC_RESET)
        return ALC_E_MALFORMED;
    PUT64(w, c->request_id);
    PUT64(w, c->command_id);
    PUT8(w, c->kind);
    if (c->kind == ALC_LEVITATE)
        PUT8(w, c->on ? 1 : 0);
    for (i = 0; i < float_params(c->kind); i++)
        put_f64(w, c->floats[i]);
    if (c->kind == ALC_ERROR_SEED)
        PUT64(w, c->seed);
    if (c->kind == ALC_ERROR_VALUES) {
        for (i = 0; i < ALC_ERROR_VALUE_FLOATS; i++)
            put_f64(w, c->error_values[i]);
        PUT64(w, c->noise_seed);
    }
    return 0;
}

static void get_command(reader *r, alc_command *c)
{
    int i;
    memset(c, 0, sizeof *c);
    c->request_id = get_uint(r, 8);
    c->command_id = get_uint(r, 8);
    c->kind = (uint8_t)get_uint(r, 1);
    if (c->kind < ALC_LEVITATE || c->kind > ALC_RESET) {
        r->bad = 1;
        return;
    }
    if (c->kind == ALC_LEVITATE)
        c->on = get_bool(r);
    for (i = 0; i < float_params(c->kind); i++)
        c->floats[i] = get_f64(r);
    if (c->kind == ALC_ERROR_SEED)
        c->seed = get_uint(r, 8);
    if (c->kind == ALC_ERROR_VALUES) {
        for (i = 0; i < ALC_ERROR_VALUE_FLOATS; i++)
            c->error_values[i] = get_f64(r);
        c->noise_seed = get_uint(r, 8);
    }
}

/* ---- frames ---- */

int alc_encode(const alc_frame *f, const uint8_t key[16], uint8_t *out, size_t cap)
{
    writer w;
    size_t payload_len, i;
    uint64_t mac;
    uint32_t crc;
    int rc = 0;
    w.p = out;
    w.len = 0;
    w.cap = cap;
    w.overflow = 0;
    put(&w, "ALCB", 4);
    PUT16(&w, f->version);
    PUT8(&w, f->type);
    PUT8(&w, f->flags);
    PUT64(&w, f->session_id);
    PUT32(&w, f->seq);
    PUT32(&w, 0); /* payload length and reserved, written below */
    switch (f->type) {
    case ALC_HELLO:
        PUT16(&w, f->u.hello.min_version);
        PUT16(&w, f->u.hello.max_version);
        PUT64(&w, f->u.hello.bridge_nonce);
        break;
    case ALC_HELLO_ACK: {
        const alc_hello_ack *a = &f->u.hello_ack;
        if (a->name_len > ALC_MAX_NAME_LEN)
            return ALC_E_MALFORMED;
        PUT8(&w, a->status);
        PUT16(&w, a->version);
        PUT16(&w, a->min_version);
        PUT16(&w, a->max_version);
        PUT64(&w, a->bridge_nonce);
        put_f64(&w, a->sample_rate_hz);
        PUT8(&w, a->accelerometers);
        PUT8(&w, a->has_truth ? 1 : 0);
        PUT32(&w, a->block_period_us);
        PUT32(&w, a->watchdog_timeout_ms);
        PUT64(&w, a->next_block_seq);
        for (i = 0; i < 6; i++)
            put_f64(&w, a->limits[i]);
        put_text(&w, a->name, a->name_len);
        for (i = 0; i < 5; i++)
            put_f64(&w, a->ranges[i]);
        break;
    }
    case ALC_SAMPLE_BLOCK: {
        const alc_fragment *g = &f->u.fragment;
        PUT64(&w, g->block_seq);
        PUT16(&w, g->index);
        PUT16(&w, g->count);
        PUT32(&w, g->total_len);
        put(&w, g->data, g->data_len);
        break;
    }
    case ALC_COMMAND:
        rc = put_command(&w, &f->u.command);
        break;
    case ALC_ACK: {
        const alc_ack *a = &f->u.ack;
        if (a->reason_len > ALC_REASON_LEN)
            return ALC_E_MALFORMED;
        PUT64(&w, a->request_id);
        PUT64(&w, a->command_id);
        PUT8(&w, a->accepted ? 1 : 0);
        PUT64(&w, a->effective_sample);
        put_text(&w, a->reason, a->reason_len);
        break;
    }
    case ALC_HEARTBEAT:
        PUT64(&w, f->u.heartbeat.uptime_ms);
        PUT8(&w, f->u.heartbeat.watchdog_tripped ? 1 : 0);
        break;
    case ALC_FAULT:
        PUT16(&w, f->u.fault.code);
        put_text(&w, f->u.fault.text, f->u.fault.text_len);
        break;
    case ALC_BLOCK_REQUEST:
        PUT64(&w, f->u.block_request_id);
        break;
    default:
        return ALC_E_MALFORMED;
    }
    if (rc != 0)
        return rc;
    payload_len = w.len - ALC_HEADER_LEN;
    PUT64(&w, f->counter);
    if (w.overflow || payload_len > ALC_MAX_PAYLOAD_LEN)
        return ALC_E_NO_ROOM;
    out[20] = (uint8_t)payload_len;
    out[21] = (uint8_t)(payload_len >> 8);
    mac = alc_siphash24(key, out, w.len);
    PUT64(&w, mac);
    crc = alc_crc32c(out, w.len);
    PUT32(&w, crc);
    if (w.overflow)
        return ALC_E_NO_ROOM;
    return (int)w.len;
}

int alc_decode(const uint8_t *bytes, size_t n, const uint8_t key[16], alc_frame *f)
{
    reader r;
    size_t declared, body_end, i;
    int independent;
    if (n < ALC_OVERHEAD_LEN)
        return ALC_E_TOO_SHORT;
    if (n > ALC_MAX_DATAGRAM_LEN)
        return ALC_E_TOO_LONG;
    if (memcmp(bytes, "ALCB", 4) != 0)
        return ALC_E_BAD_MAGIC;
    memset(f, 0, sizeof *f);
    r.p = bytes;
    r.len = ALC_HEADER_LEN;
    r.pos = 4;
    r.bad = 0;
    f->version = (uint16_t)get_uint(&r, 2);
    /* Before version 3 a frame had no counter and MAC: its length fields mean something else. */
    if (f->version < ALC_FIRST_AUTHENTICATED_VERSION)
        return ALC_E_UNSUPPORTED_VERSION;
    f->type = (uint8_t)get_uint(&r, 1);
    f->flags = (uint8_t)get_uint(&r, 1);
    f->session_id = get_uint(&r, 8);
    f->seq = (uint32_t)get_uint(&r, 4);
    declared = (size_t)get_uint(&r, 2);
    if (declared != n - ALC_OVERHEAD_LEN)
        return ALC_E_LENGTH_MISMATCH;
    body_end = ALC_HEADER_LEN + declared;
    if (rd32(bytes + n - 4) != alc_crc32c(bytes, n - 4))
        return ALC_E_BAD_CRC;
    if (rd64(bytes + body_end + 8) != alc_siphash24(key, bytes, body_end + 8))
        return ALC_E_BAD_MAC;
    f->counter = rd64(bytes + body_end);
    if (f->type < ALC_HELLO || f->type > ALC_BLOCK_REQUEST)
        return ALC_E_UNKNOWN_TYPE;
    independent = f->type == ALC_HELLO || f->type == ALC_HELLO_ACK || f->type == ALC_FAULT;
    if (f->version != ALC_WIRE_VERSION && !independent)
        return ALC_E_UNSUPPORTED_VERSION;
    r.p = bytes + ALC_HEADER_LEN;
    r.len = declared;
    r.pos = 0;
    switch (f->type) {
    case ALC_HELLO:
        f->u.hello.min_version = (uint16_t)get_uint(&r, 2);
        f->u.hello.max_version = (uint16_t)get_uint(&r, 2);
        f->u.hello.bridge_nonce = get_uint(&r, 8);
        /* later versions may append fields */
        return r.bad ? ALC_E_MALFORMED : 0;
    case ALC_HELLO_ACK: {
        alc_hello_ack *a = &f->u.hello_ack;
        uint64_t nan_bits = 0x7FF8000000000000ull;
        a->status = (uint8_t)get_uint(&r, 1);
        if (a->status > 1)
            return ALC_E_MALFORMED;
        a->version = (uint16_t)get_uint(&r, 2);
        a->min_version = (uint16_t)get_uint(&r, 2);
        a->max_version = (uint16_t)get_uint(&r, 2);
        a->bridge_nonce = get_uint(&r, 8);
        a->sample_rate_hz = get_f64(&r);
        a->accelerometers = (uint8_t)get_uint(&r, 1);
        a->has_truth = get_bool(&r);
        a->block_period_us = (uint32_t)get_uint(&r, 4);
        a->watchdog_timeout_ms = (uint32_t)get_uint(&r, 4);
        a->next_block_seq = get_uint(&r, 8);
        for (i = 0; i < 6; i++)
            a->limits[i] = get_f64(&r);
        get_text(&r, a->name, &a->name_len, ALC_MAX_NAME_LEN);
        if (r.bad)
            return ALC_E_MALFORMED;
        /* required when accepted; a refusal may end before them */
        if (a->status == 0 || r.pos != r.len) {
            for (i = 0; i < 5; i++)
                a->ranges[i] = get_f64(&r);
        } else {
            for (i = 0; i < 5; i++)
                memcpy(&a->ranges[i], &nan_bits, 8);
        }
        return r.bad ? ALC_E_MALFORMED : 0;
    }
    case ALC_SAMPLE_BLOCK: {
        alc_fragment *g = &f->u.fragment;
        g->block_seq = get_uint(&r, 8);
        g->index = (uint16_t)get_uint(&r, 2);
        g->count = (uint16_t)get_uint(&r, 2);
        g->total_len = (uint32_t)get_uint(&r, 4);
        if (r.bad || g->count == 0 || g->index >= g->count)
            return ALC_E_MALFORMED;
        g->data_len = (uint16_t)(r.len - r.pos);
        g->data = r.p + r.pos;
        return 0;
    }
    case ALC_COMMAND:
        get_command(&r, &f->u.command);
        break;
    case ALC_ACK: {
        alc_ack *a = &f->u.ack;
        a->request_id = get_uint(&r, 8);
        a->command_id = get_uint(&r, 8);
        a->accepted = get_bool(&r);
        a->effective_sample = get_uint(&r, 8);
        get_text(&r, a->reason, &a->reason_len, ALC_REASON_LEN);
        if (a->accepted && a->reason_len > 0)
            return ALC_E_MALFORMED;
        break;
    }
    case ALC_HEARTBEAT:
        f->u.heartbeat.uptime_ms = get_uint(&r, 8);
        f->u.heartbeat.watchdog_tripped = get_bool(&r);
        break;
    case ALC_FAULT:
        f->u.fault.code = (uint16_t)get_uint(&r, 2);
        get_text(&r, f->u.fault.text, &f->u.fault.text_len, ALC_MAX_FAULT_TEXT_LEN);
        /* later versions may append fields */
        return r.bad ? ALC_E_MALFORMED : 0;
    default: /* ALC_BLOCK_REQUEST */
        f->u.block_request_id = get_uint(&r, 8);
        break;
    }
    /* the fixed layouts end exactly */
    return (r.bad || r.pos != r.len) ? ALC_E_MALFORMED : 0;
}
