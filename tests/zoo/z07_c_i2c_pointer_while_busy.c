// zoo: expect=srf02-i2c-wait bench=i2c
// Plain write()/read() on /dev/i2c-N: selects the range register right after the command
// (the busy part NAKs it; the error is ignored), waits, then reads 2 bytes "from register 2".
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

int main(int argc, char **argv) {
    int fd = open(argc > 3 ? argv[3] : "/dev/i2c-1", O_RDWR);
    if (fd < 0 || ioctl(fd, I2C_SLAVE, 0x70) < 0) { perror("i2c"); return 1; }
    unsigned char cmd[2] = {0x00, 0x51}, reg = 0x02, buf[2];
    write(fd, cmd, 2);
    write(fd, &reg, 1);  /* too early: NAKed, error not checked */
    usleep(100000);
    memset(buf, 0xff, sizeof buf);
    read(fd, buf, 2);
    printf("range %d cm\n", buf[0] << 8 | buf[1]);
    return 0;
}
