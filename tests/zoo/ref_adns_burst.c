// zoo: expect=none
// C spidev: mode 3, 1 MHz; Motion_Burst as one SPI_IOC_MESSAGE of two transfers, the address
// with delay_usecs = 75 (tSRAD for Motion) and the 7 data bytes; every 3 ms.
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
    uint8_t mode = SPI_MODE_3;
    uint32_t speed = 1000000;
    ioctl(fd, SPI_IOC_WR_MODE, &mode);
    ioctl(fd, SPI_IOC_WR_MAX_SPEED_HZ, &speed);
    for (int i = 0; i < 30; i++) {
        uint8_t addr = 0x50, tx[7] = {0}, rx[7] = {0}, dummy = 0;
        struct spi_ioc_transfer t[2];
        memset(t, 0, sizeof t);
        t[0].tx_buf = (unsigned long)&addr; t[0].rx_buf = (unsigned long)&dummy; t[0].len = 1;
        t[0].delay_usecs = 75;
        t[1].tx_buf = (unsigned long)tx; t[1].rx_buf = (unsigned long)rx; t[1].len = 7;
        if (ioctl(fd, SPI_IOC_MESSAGE(2), t) < 0) { perror("burst"); return 1; }
        usleep(3000);
    }
    printf("ok\n");
    return 0;
}
