/*
 * model_description.h - what the project's C hosts (fmi_host.c, fuzz_fmi2.c) read of an unpacked FMU's
 * modelDescription.xml: the file's text and an element's attributes. Not an XML parser: enough for the
 * model descriptions our build writes (attributes in double quotes, one element per tag).
 */
#ifndef MWIP_MODEL_DESCRIPTION_H
#define MWIP_MODEL_DESCRIPTION_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The whole file as a malloc'ed, NUL-terminated string, or NULL. */
static char* read_text(const char* path) {
    FILE* f = fopen(path, "rb");
    if (!f) return NULL;
    char* text = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long n = ftell(f);
        if (n >= 0 && fseek(f, 0, SEEK_SET) == 0 && (text = malloc((size_t)n + 1))) {
            if (fread(text, 1, (size_t)n, f) == (size_t)n) {
                text[n] = '\0';
            } else {
                free(text);
                text = NULL;
            }
        }
    }
    fclose(f);
    return text;
}

/* The value of attribute `name` of the element whose text starts at `from` (up to its '>') into `out`:
 * 1, or 0 if it has none or the value does not fit. */
static int attribute(const char* from, const char* name, char* out, size_t size) {
    char key[128];
    if (!from) return 0;
    snprintf(key, sizeof key, " %s=\"", name);
    const char* end = strchr(from, '>');
    const char* p = strstr(from, key);
    if (!p || (end && p > end)) return 0;
    p += strlen(key);
    const char* q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= size) return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 1;
}

#endif
