# net: listen addresses and limits, the one listener (accept loop, connection
# register, drain) of the HTTP server and the ingest listener, the router
# (routes, auth, the request and response types), the Beast HTTP server, the
# dashboard's static files.
# Knows nothing of the store or the domain: handlers are passed in. Links wire
# only for the one error-body builder (wire/error_json.h).
servodrift_room(net listen.cc listener.cc router.cc auth_limiter.cc http_server.cc static_files.cc)
target_link_libraries(servodrift_net
  PUBLIC servodrift_core nlohmann_json::nlohmann_json
  PRIVATE servodrift_wire servodrift_metrics servodrift_tls servodrift_version Boost::headers
          OpenSSL::Crypto
          spdlog::spdlog Threads::Threads)
