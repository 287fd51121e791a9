# ingest: the TCP ingest listener on Asio (net/listener.h accepts), a thin
# adapter around the transport-free session (hello, line protocol, acks),
# writing through the storage room's single writer.
servodrift_room(ingest ingest_session.cc ingest_server.cc)
target_link_libraries(servodrift_ingest
  PUBLIC servodrift_core servodrift_net servodrift_wire servodrift_storage
  PRIVATE servodrift_metrics servodrift_tls Boost::headers
          spdlog::spdlog Threads::Threads)
