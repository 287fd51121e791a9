// ESLint flat config of the dashboard and its node scripts. `npm run lint` (in web/) runs it
// from the repository root, so that tests/web/ and tests/bench/ are inside its base path:
//   eslint -c web/eslint.config.js web tests/web tests/bench
// tests/run.sh runs it as the step "web: eslint". No rule is disabled.
import js from '@eslint/js';
import globals from 'globals';

export default [
  { ignores: ['web/dist/', 'web/node_modules/', 'build/', 'var/'] },
  js.configs.recommended,
  {
    files: ['**/*.js', '**/*.mjs'],
    languageOptions: { ecmaVersion: 2022, sourceType: 'module' },
    linterOptions: { reportUnusedDisableDirectives: 'error' },
    rules: {
      'no-unused-vars': ['error', { args: 'after-used', argsIgnorePattern: '^_', caughtErrors: 'none' }],
      eqeqeq: ['error', 'always'],
      'no-var': 'error',
      'prefer-const': 'error',
    },
  },
  {
    // The dashboard: browser ES modules; uPlot is a classic script (window.uPlot).
    files: ['web/src/**/*.js'],
    languageOptions: { globals: { ...globals.browser } },
  },
  {
    // Build script, unit tests, e2e test and benchmark: node. The e2e and benchmark scripts
    // also hand functions to page.evaluate(), which run in the page.
    files: ['web/scripts/**/*.mjs', 'web/eslint.config.js', 'tests/web/**/*.mjs', 'tests/bench/**/*.mjs'],
    languageOptions: { globals: { ...globals.node } },
  },
  {
    files: ['tests/web/dashboard_e2e.mjs', 'tests/bench/dashboard_bench.mjs'],
    languageOptions: { globals: { ...globals.browser } },
  },
];
