# wire: the formats samples arrive in (CSV, NDJSON, the TCP line protocol) and
# the JSON helpers. Standard library, nlohmann-json and core only.
servodrift_room(wire csv.cc error_json.cc ingest_protocol.cc)
target_link_libraries(servodrift_wire PUBLIC servodrift_core nlohmann_json::nlohmann_json)
