#include "server/cli.h"

int main(int argc, char** argv) { return servodrift::server::RunCli(argc, argv); }
