/*
 * deasense native binary: bind to the oldest versions of the symbols that glibc 2.34
 * moved from libdl/libpthread into libc (and so versioned GLIBC_2.34), so that FMUs built
 * on a new distribution load on older ones too (libdl and libpthread are linked for
 * those, see compile.py).  Included by every source file that calls them.
 */
#ifndef DEASENSE_GLIBC_COMPAT_H
#define DEASENSE_GLIBC_COMPAT_H

#if defined(__x86_64__) && defined(__GLIBC__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dlclose,dlclose@GLIBC_2.2.5");
__asm__(".symver pthread_once,pthread_once@GLIBC_2.2.5");
__asm__(".symver pthread_key_create,pthread_key_create@GLIBC_2.2.5");
__asm__(".symver pthread_key_delete,pthread_key_delete@GLIBC_2.2.5");
__asm__(".symver pthread_setspecific,pthread_setspecific@GLIBC_2.2.5");
#endif

#endif
