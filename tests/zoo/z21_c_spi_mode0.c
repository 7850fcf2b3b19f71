// zoo: expect=adns-spi-mode
// spidev in C, left in SPI mode 0 (the spidev default) at 4 MHz.
#include <fcntl.h>
#include <linux/spi/spidev.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

int main(int argc, char **argv) {
    int fd = open(argc > 4 ? argv[4] : "/dev/spidev0.0", O_RDWR);
    if (fd < 0) { perror("spi"); return 1; }
    uint8_t mode = SPI_MODE_0;
    uint32_t speed = 4000000;
    ioctl(fd, SPI_IOC_WR_MODE, &mode);
    ioctl(fd, SPI_IOC_WR_MAX_SPEED_HZ, &speed);
    uint8_t tx[2] = {0x00, 0x00}, rx[2] = {0, 0};
    struct spi_ioc_transfer t[2];
    memset(t, 0, sizeof t);
    t[0].tx_buf = (unsigned long)tx; t[0].rx_buf = (unsigned long)rx; t[0].len = 1; t[0].delay_usecs = 75;
    t[1].tx_buf = (unsigned long)(tx + 1); t[1].rx_buf = (unsigned long)(rx + 1); t[1].len = 1;
    ioctl(fd, SPI_IOC_MESSAGE(2), t);
    printf("product 0x%02x\n", rx[1]);
    return 0;
}
