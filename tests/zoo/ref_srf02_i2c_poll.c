// zoo: expect=none bench=i2c
// write()/read() on /dev/i2c-N: command, poll register 0 until it is not 0xFF (a NAK means
// busy too), then select register 2 and read the 2 range bytes.
#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <stdio.h>
#include <sys/ioctl.h>
#include <unistd.h>

int main(int argc, char **argv) {
    int fd = open(argc > 3 ? argv[3] : "/dev/i2c-1", O_RDWR);
    if (fd < 0 || ioctl(fd, I2C_SLAVE, 0x70) < 0) { perror("i2c"); return 1; }
    unsigned char cmd[2] = {0x00, 0x51}, reg0 = 0x00, reg2 = 0x02, rev = 0xff, buf[2];
    if (write(fd, cmd, 2) != 2) { perror("command"); return 1; }
    for (int i = 0; i < 100; i++) {
        usleep(10000);
        if (write(fd, &reg0, 1) == 1 && read(fd, &rev, 1) == 1 && rev != 0xff) break;
    }
    if (write(fd, &reg2, 1) != 1 || read(fd, buf, 2) != 2) { perror("range"); return 1; }
    printf("revision %d range %d cm\n", rev, buf[0] << 8 | buf[1]);
    return 0;
}
