/* The weight image, embedded in the GAP8 bare-metal build (the Makefile names the file). */
    .section .ext.image, "a"
    .balign 8
    .global nfc_bare_image
nfc_bare_image:
    .incbin NFC_BARE_IMAGE_FILE
    .global nfc_bare_image_end
nfc_bare_image_end:
