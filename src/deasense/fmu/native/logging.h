/*
 * deasense native binary: messages to the host's logger.
 *
 * Error and warning messages reach the logger whatever loggingOn says (FMI 2.0.4 and
 * FMI 3.0: loggingOn switches debug logging only).  Messages produced while this thread
 * holds the GIL wait and go to the host's logger once it is released: a logger that
 * blocks (on a lock another thread holds while it calls an FMU) must not do so with the
 * GIL held.
 */
#ifndef DEASENSE_LOGGING_H
#define DEASENSE_LOGGING_H

#include "instance.h"

/* To the host's logger, or queued until the GIL is given back (no instance needed). */
void send_log(const Logger *lg, const char *instance, Status status, const char *category,
              const char *message);
/* An error message before there is an instance to log against (instantiation). */
void log_error_to(const Logger *lg, const char *instance, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* Delivers what waited for the GIL (called by gil_give). */
void log_flush_pending(void);

/* A message of the instance: debug messages (ST_OK) only with logging on and their
 * category enabled; others always, and they count for outcome(). */
void log_message(Instance *I, Status status, const char *category, const char *message);
void logf_(Instance *I, Status status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* Forwards what the slave put in its log queue (pythonfmu's LogMsg objects). */
void drain(Instance *I);
/* After a Python call: NULL result -> the exception is logged as an error. */
Status python_result(Instance *I, PyObj *result, const char *function);
/* The call's status: its own, or ST_ERROR if the model logged an error during it. */
Status outcome(Instance *I, Status status);
const char *status_category(Status s);

#endif
