/*
 * check_main.c: a filter the Rust tests run to compare the C codec with the Rust one (not part
 * of the codec, and the only file here that uses stdio). Each input line is a request, each
 * output line its answer, in hexadecimal:
 *   "D <key> <datagram>" -> "OK <the frame decoded and encoded again>" or "ERR <code>"
 *   "H <key> <bytes>"    -> "H <SipHash-2-4, 16 hex digits>"
 *   "C <bytes>"          -> "C <CRC-32C, 8 hex digits>"
 */
#include <stdio.h>
#include "alc_codec.h"

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (s[0] && s[1] && s[0] != ' ' && s[0] != '\n' && n < cap) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1)
            break;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static const char *field(const char *s)
{
    while (*s && *s != ' ')
        s++;
    return *s ? s + 1 : s;
}

int main(void)
{
    static char line[8192];
    static uint8_t in[4096], out[4096];
    uint8_t key[16];
    alc_frame f;
    size_t n, i;
    while (fgets(line, sizeof line, stdin)) {
        const char *p = field(line);
        if (line[0] == 'C') {
            n = unhex(p, in, sizeof in);
            printf("C %08x\n", (unsigned)alc_crc32c(in, n));
        } else {
            memset(key, 0, 16);
            unhex(p, key, 16);
            n = unhex(field(p), in, sizeof in);
            if (line[0] == 'H') {
                printf("H %016llx\n", (unsigned long long)alc_siphash24(key, in, n));
            } else {
                int rc = alc_decode(in, n, key, &f);
                if (rc == 0)
                    rc = alc_encode(&f, key, out, sizeof out);
                if (rc < 0) {
                    printf("ERR %d\n", rc);
                } else {
                    printf("OK ");
                    for (i = 0; i < (size_t)rc; i++)
                        printf("%02x", out[i]);
                    printf("\n");
                }
            }
        }
        fflush(stdout);
    }
    return 0;
}
