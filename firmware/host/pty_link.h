/* The emulator's end of a pseudo-terminal: master fd (non-blocking), the slave held open in
 * raw mode so that the link stays up while no host is attached, and an optional symlink
 * that always points to the current slave (like /dev/serial/by-id on a real machine). */
#ifndef PTY_LINK_H
#define PTY_LINK_H

#include <stddef.h>

#define PTY_PATH_MAX 256

typedef struct {
    int master;
    int slave;
    char slave_path[PTY_PATH_MAX];
    const char *link_path; /* NULL: no symlink */
    int linked;            /* the symlink exists and is ours */
} pty_link_t;

/* Returns 0, or -1 with errno set. */
int pty_link_open(pty_link_t *link, const char *link_path);

/* Closes both ends (the host sees a hang-up) and removes the symlink. */
void pty_link_close(pty_link_t *link);

/* The path a host should open: the symlink when there is one. */
const char *pty_link_path(const pty_link_t *link);

#endif
