/* robotd reference MCU firmware for the ATmega2560: see mcu.c (logic), hal.h (hardware). */
#include <avr/interrupt.h>

#include "hal.h"
#include "mcu.h"

int main(void)
{
    hal_init();
    sei();
    mcu_init();
    for (;;) {
        mcu_poll();
        hal_idle();
    }
}
