/* zoo: expect=adns-timing
 * SPI_IOC_MESSAGE(2) with delay_usecs = 50 after the address byte for every register: right for
 * Delta_X, too short for Motion, whose tSRAD is 75 us. */
#include <fcntl.h>
#include <linux/spi/spidev.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

static int fd;

static uint8_t rd(uint8_t reg) {
    uint8_t tx[2] = {reg, 0}, rx[2] = {0, 0};
    struct spi_ioc_transfer t[2];
    memset(t, 0, sizeof t);
    t[0].tx_buf = (unsigned long)&tx[0];
    t[0].rx_buf = (unsigned long)&rx[0];
    t[0].len = 1;
    t[0].delay_usecs = 50;
    t[0].speed_hz = 1000000;
    t[1].tx_buf = (unsigned long)&tx[1];
    t[1].rx_buf = (unsigned long)&rx[1];
    t[1].len = 1;
    t[1].speed_hz = 1000000;
    if (ioctl(fd, SPI_IOC_MESSAGE(2), t) < 0) perror("spi");
    return rx[1];
}

int main(int argc, char **argv) {
    fd = open(argv[4], O_RDWR);
    uint8_t mode = SPI_MODE_3;
    uint32_t hz = 1000000;
    ioctl(fd, SPI_IOC_WR_MODE, &mode);
    ioctl(fd, SPI_IOC_WR_MAX_SPEED_HZ, &hz);
    printf("product 0x%02x\n", rd(0x00));
    for (int i = 0; i < 50; i++) {
        if (rd(0x02) & 0x80) {
            rd(0x03);
            rd(0x04);
        }
        usleep(4000);
    }
    return 0;
}
