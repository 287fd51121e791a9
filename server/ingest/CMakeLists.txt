# ingest: the TCP ingest listener (hello, line protocol, acks) on Asio,
# writing through the storage room's single writer.
servodrift_room(ingest ingest_server.cc)
target_link_libraries(servodrift_ingest
  PUBLIC servodrift_core servodrift_net
  PRIVATE servodrift_wire servodrift_storage servodrift_metrics servodrift_tls Boost::headers
          spdlog::spdlog Threads::Threads)
