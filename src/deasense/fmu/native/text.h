/*
 * deasense native binary: small string helpers shared by every part of the binary.
 */
#ifndef DEASENSE_TEXT_H
#define DEASENSE_TEXT_H

#include <stddef.h>

/* A growing, always NUL-terminated message buffer (buf NULL while empty).  Out of memory
 * truncates the text instead of failing: the messages are for people. */
typedef struct {
    char *buf;
    size_t len, cap;
} Text;

char *dup_str(const char *s);
void text_add(Text *t, const char *s, size_t n);
void text_printf(Text *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
void free_strings(char **s, size_t n);

#endif
