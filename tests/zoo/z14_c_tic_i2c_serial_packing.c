// zoo: expect=tic-packet-format
// I2C_RDWR to the Tic at 14 with the serial encoding (top-bits byte + 7-bit groups): 6 bytes.
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <linux/i2c.h>
#include <stdio.h>
#include <sys/ioctl.h>
#include <unistd.h>

static int send(int fd, unsigned char *buf, int n) {
    struct i2c_msg msg = {.addr = 14, .flags = 0, .len = (unsigned short)n, .buf = buf};
    struct i2c_rdwr_ioctl_data data = {.msgs = &msg, .nmsgs = 1};
    return ioctl(fd, I2C_RDWR, &data);
}

int main(int argc, char **argv) {
    int fd = open(argc > 3 ? argv[3] : "/dev/i2c-1", O_RDWR);
    if (fd < 0) { perror("open"); return 1; }
    unsigned char safe[1] = {0x83};
    unsigned char target[6] = {0xE0, 0x01, 0x10, 0x03, 0x00, 0x00};  /* 400 the serial way */
    send(fd, safe, 1);
    send(fd, target, 6);
    return 0;
}
