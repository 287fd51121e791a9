# Redocly CLI (web/package.json devDependencies) lint configuration of the
# service's OpenAPI document (GET /api/v1/openapi.json), run by
# tests/web/openapi_validate.mjs on the document a fresh service serves.
# The recommended rules, all of them at their recommended severity: the
# document must give no error and no warning.
extends:
  - recommended
