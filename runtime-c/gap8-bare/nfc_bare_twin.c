/* The host twin of the GAP8 bare-metal build (make gap8-bare-twin): the same application
 * (gap8_bare_main.c) and the kernels' GAP8 form, with the GAP8 instructions in portable C
 * (NFC_GAP8_PORTABLE) and the host backend, so that the checksum the ELF must print is seen
 * here. Usage: gap8-bare/twin [IMAGE] (default: the weight image in the current folder). */
#include <stdio.h>

int nfc_bare_main(const char *image);
void nfc_bare_print_layer_cycles(void);

/* the host backend counts no cycles per layer */
void nfc_bare_print_layer_cycles(void) { printf("  (the host twin does not count cycles per layer)\n"); }

int main(int argc, char **argv)
{
    return nfc_bare_main(argc > 1 ? argv[1] : NFC_BARE_IMAGE_FILE);
}
