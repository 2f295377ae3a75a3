#include "drystone/firmware_like/cli.hpp"

int main(int argc, char** argv) { return drystone::firmware_like::run_cli(argc, argv); }
