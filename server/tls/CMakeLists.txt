# tls: server and client TLS contexts (OpenSSL 3 via Boost.Asio SSL) and the
# stream that is TLS or plain, for both listeners and the `feed` client.
servodrift_room(tls tls.cc)
target_link_libraries(servodrift_tls PUBLIC servodrift_core Boost::headers OpenSSL::SSL
                                     PRIVATE OpenSSL::Crypto)
