# client: `servodrift feed`, the TCP ingest client (sources, transport,
# resend). No SQLite, no HTTP server: wire formats and TLS only.
servodrift_room(client feed.cc frame.cc table_source.cc)
target_link_libraries(servodrift_client
  PUBLIC servodrift_core servodrift_wire
  PRIVATE servodrift_tls OpenSSL::SSL OpenSSL::Crypto Threads::Threads)
