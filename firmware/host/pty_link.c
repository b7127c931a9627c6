#define _GNU_SOURCE
#include "pty_link.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

int pty_link_open(pty_link_t *link, const char *link_path)
{
    struct termios tio;

    link->master = -1;
    link->slave = -1;
    link->link_path = link_path;
    link->linked = 0;
    link->master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (link->master < 0) {
        return -1;
    }
    if (grantpt(link->master) != 0 || unlockpt(link->master) != 0 ||
        ptsname_r(link->master, link->slave_path, sizeof link->slave_path) != 0) {
        goto fail;
    }
    link->slave = open(link->slave_path, O_RDWR | O_NOCTTY);
    if (link->slave < 0 || tcgetattr(link->slave, &tio) != 0) {
        goto fail;
    }
    cfmakeraw(&tio);
    cfsetispeed(&tio, B9600);
    cfsetospeed(&tio, B9600);
    if (tcsetattr(link->slave, TCSANOW, &tio) != 0) {
        goto fail;
    }
    if (link_path != NULL) {
        struct stat info;
        if (lstat(link_path, &info) == 0 && S_ISLNK(info.st_mode)) {
            unlink(link_path); /* a stale link from an earlier run; never a regular file */
        }
        if (symlink(link->slave_path, link_path) != 0) {
            goto fail;
        }
        link->linked = 1;
    }
    return 0;
fail : {
    int saved = errno;
    pty_link_close(link);
    errno = saved;
    return -1;
}
}

void pty_link_close(pty_link_t *link)
{
    if (link->linked) {
        unlink(link->link_path);
        link->linked = 0;
    }
    if (link->slave >= 0) {
        close(link->slave);
    }
    if (link->master >= 0) {
        close(link->master);
    }
    link->slave = -1;
    link->master = -1;
}

const char *pty_link_path(const pty_link_t *link)
{
    return link->link_path != NULL ? link->link_path : link->slave_path;
}
