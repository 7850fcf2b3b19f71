// zoo: expect=srf02-serial-wait
// C termios at 9600 8N2: the ranging and the get-range in one write() ("the wall is close").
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
    tio.c_cflag |= CSTOPB;
    tio.c_cc[VMIN] = 0;
    tio.c_cc[VTIME] = 5;
    tcsetattr(fd, TCSANOW, &tio);
    unsigned char both[4] = {0x00, 0x51, 0x00, 0x5E}, reply[2] = {0, 0};
    write(fd, both, 4);
    read(fd, reply, 2);
    printf("%d cm\n", reply[0] << 8 | reply[1]);
    return 0;
}
