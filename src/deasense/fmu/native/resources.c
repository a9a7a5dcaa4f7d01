/*
 * deasense native binary: resource locations (see resources.h).
 */
#define _GNU_SOURCE
#include "resources.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

static int hexval(int c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* The path part of a file URI (or a bare absolute path), NULL with *why set. */
static const char *uri_path_part(const char *uri, const char **why) {
    const char *p = uri;
    if (strncasecmp(p, "file:", 5) == 0) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') {          /* authority */
            p += 2;
            const char *slash = strchr(p, '/');
            if (!slash) {
                *why = "file URI without a path";
                return NULL;
            }
            size_t hl = (size_t)(slash - p);
            if (!(hl == 0 || (hl == 9 && strncasecmp(p, "localhost", 9) == 0))) {
                *why = "file URI names a remote host (only local files can be used)";
                return NULL;
            }
            p = slash;
        }
        if (p[0] != '/') {
            *why = "file URI without an absolute path";
            return NULL;
        }
    } else if (uri[0] != '/') {
        *why = "not a file URI (expected file:///absolute/path)";
        return NULL;
    }
    return p;
}

static void strip_trailing_slashes(char *s, size_t k) {
    while (k > 1 && s[k - 1] == '/') k--;
    s[k] = 0;
}

static char *copy_path(const char *path, const char **why) {
    size_t n = strlen(path);
    char *out = malloc(n + 1);
    if (!out) {
        *why = "out of memory";
        return NULL;
    }
    memcpy(out, path, n + 1);
    strip_trailing_slashes(out, n);
    return out;
}

/* '?' and '#' are kept as part of the path: hosts that do not escape them mean a file
 * name, not a query. */
char *uri_to_path(const char *uri, const char **why) {
    if (!uri || !*uri) {
        *why = "no fmuResourceLocation given";
        return NULL;
    }
    if (uri[0] == '/') return copy_path(uri, why);  /* not a URI: a path, '%' and all */
    const char *p = uri_path_part(uri, why);
    if (!p) return NULL;
    size_t n = strlen(p);
    char *out = malloc(n + 1);
    if (!out) {
        *why = "out of memory";
        return NULL;
    }
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        if (p[i] == '%') {
            int hi = i + 1 < n ? hexval((unsigned char)p[i + 1]) : -1;
            int lo = i + 2 < n ? hexval((unsigned char)p[i + 2]) : -1;
            if (hi < 0 || lo < 0) {
                free(out);
                *why = "malformed percent-encoding in the resource URI";
                return NULL;
            }
            int c = hi * 16 + lo;
            if (c == 0) {
                free(out);
                *why = "%00 in the resource URI";
                return NULL;
            }
            out[k++] = (char)c;
            i += 2;
        } else {
            out[k++] = p[i];
        }
    }
    strip_trailing_slashes(out, k);
    return out;
}

char *native_path(const char *path, const char **why) {
    if (!path || !*path) {
        *why = "no resourcePath given (this FMU needs its resources folder)";
        return NULL;
    }
    if (strncasecmp(path, "file:", 5) == 0) return uri_to_path(path, why);
    if (path[0] != '/') {
        *why = "not an absolute path";
        return NULL;
    }
    return copy_path(path, why);
}

int read_entry_module(const char *resources, const char *location, const char *location_name,
                      char *module, size_t nmodule, char *why, size_t nwhy) {
    char path[4096];
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    FILE *f = fopen(path, "r");
    if (!f) {
        DIR *dir = opendir(resources);
        if (dir) {
            closedir(dir);
            snprintf(why, nwhy, "%s is missing: the FMU's resources are incomplete", path);
        } else {
            snprintf(why, nwhy, "the resources folder %s does not exist (%s '%s'); extract "
                     "the whole FMU", resources, location_name, location);
        }
        return -1;
    }
    if (!fgets(module, (int)nmodule, f)) module[0] = 0;
    fclose(f);
    module[strcspn(module, "\r\n \t")] = 0;
    if (!module[0]) {
        snprintf(why, nwhy, "%s is empty", path);
        return -1;
    }
    return 0;
}
