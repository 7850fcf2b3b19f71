// zoo: expect=serial-line-settings
// Raw termios at 9600 without CSTOPB: one stop bit to the SRF02.
#include <fcntl.h>
#include <stdio.h>
#include <termios.h>
#include <unistd.h>

int main(int argc, char **argv) {
    int fd = open(argv[1], O_RDWR | O_NOCTTY);
    if (fd < 0) { perror("tty"); return 1; }
    struct termios tio;
    tcgetattr(fd, &tio);
    cfmakeraw(&tio);
    cfsetspeed(&tio, B9600);
    tio.c_cflag &= ~CSTOPB;
    tio.c_cc[VMIN] = 0;
    tio.c_cc[VTIME] = 5;
    tcsetattr(fd, TCSANOW, &tio);
    unsigned char cmd[2] = {0x00, 0x54}, reply[2] = {0, 0};
    write(fd, cmd, 2);
    usleep(120000);
    read(fd, reply, 2);
    printf("%d cm\n", reply[0] << 8 | reply[1]);
    return 0;
}
