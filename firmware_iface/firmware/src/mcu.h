/* The firmware's protocol logic: watchdog, telemetry schedule, message handling. */
#ifndef ROBOTD_MCU_H
#define ROBOTD_MCU_H

#include <stdint.h>

#define FW_MAJOR 1
#define FW_MINOR 0
#define FW_PATCH 0

void mcu_init(void);
void mcu_poll(void); /* call from the main loop, as often as possible */

#endif
