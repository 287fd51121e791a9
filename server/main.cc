#include "app/cli.h"

int main(int argc, char** argv) { return servodrift::server::RunCli(argc, argv); }
