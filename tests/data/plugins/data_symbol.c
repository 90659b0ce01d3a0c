/* A library that exports the entry point's name as data, not as a
 * function: calling it would run the bytes of this array. The host must
 * refuse it before it calls anything. */
const unsigned char exohal_plugin_descriptor[16] = {0xff, 0xff, 0xff, 0xff};
