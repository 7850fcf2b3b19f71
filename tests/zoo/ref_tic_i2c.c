// zoo: expect=none
// The Tic on I2C (address 14) with I2C_RDWR: exit safe start, a target as 4 bytes little-endian,
// then get variable 0x22 (current position) with keep-alives until it is there.
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <linux/i2c.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

static int xfer(int fd, unsigned char *w, int wn, unsigned char *r, int rn) {
    struct i2c_msg m[2] = {{.addr = 14, .flags = 0, .len = (unsigned short)wn, .buf = w},
                           {.addr = 14, .flags = I2C_M_RD, .len = (unsigned short)rn, .buf = r}};
    struct i2c_rdwr_ioctl_data d = {.msgs = m, .nmsgs = rn ? 2 : 1};
    return ioctl(fd, I2C_RDWR, &d);
}

int main(int argc, char **argv) {
    int fd = open(argc > 3 ? argv[3] : "/dev/i2c-1", O_RDWR);
    if (fd < 0) { perror("open"); return 1; }
    unsigned char safe = 0x83, alive = 0x8C;
    unsigned char speed[5] = {0xE6, 0x80, 0xF0, 0xFA, 0x02};  /* 50,000,000 */
    unsigned char accel[5] = {0xEA, 0x40, 0x4B, 0x4C, 0x00};  /* 5,000,000 */
    int32_t want = 133;
    unsigned char target[5] = {0xE0, want & 0xff, (want >> 8) & 0xff, 0, 0};
    unsigned char get[2] = {0xA1, 0x22}, pos[4];
    xfer(fd, &safe, 1, NULL, 0);
    xfer(fd, speed, 5, NULL, 0);
    xfer(fd, accel, 5, NULL, 0);
    xfer(fd, target, 5, NULL, 0);
    for (int i = 0; i < 100; i++) {
        xfer(fd, get, 2, pos, 4);
        int32_t p = pos[0] | pos[1] << 8 | pos[2] << 16 | (int32_t)pos[3] << 24;
        if (p == want) { printf("at %d\n", p); return 0; }
        xfer(fd, &alive, 1, NULL, 0);
        usleep(20000);
    }
    return 1;
}
