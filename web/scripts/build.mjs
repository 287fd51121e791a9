// Builds web/dist/: the files of web/src/ as they are (plain ES modules, no bundling) plus
// uPlot's browser build and stylesheet under dist/vendor/, copied from node_modules (installed
// by `npm ci`). Nothing is fetched at build or run time.
import { cpSync, existsSync, mkdirSync, rmSync, copyFileSync, readdirSync, statSync, writeFileSync } from 'node:fs';
import { deflateSync } from 'node:zlib';
import { dirname, join, relative } from 'node:path';
import { fileURLToPath } from 'node:url';

const webDir = join(dirname(fileURLToPath(import.meta.url)), '..');
const src = join(webDir, 'src');
const dist = join(webDir, 'dist');
const uplotDist = join(webDir, 'node_modules', 'uplot', 'dist');
const vendored = ['uPlot.iife.min.js', 'uPlot.min.css'];

for (const f of vendored) {
  if (!existsSync(join(uplotDist, f))) {
    console.error(`build: ${relative(webDir, join(uplotDist, f))} is missing; run \`npm ci\` in web/ first`);
    process.exit(1);
  }
}

rmSync(dist, { recursive: true, force: true });
cpSync(src, dist, { recursive: true });
mkdirSync(join(dist, 'vendor'), { recursive: true });
for (const f of vendored) copyFileSync(join(uplotDist, f), join(dist, 'vendor', f));
copyFileSync(join(webDir, 'node_modules', 'uplot', 'LICENSE'), join(dist, 'vendor', 'uPlot.LICENSE'));

// favicon.ico (a PNG inside an ICO container, drawn here so no binary is committed): browsers
// ask for /favicon.ico on pages without an icon link, such as the server's HTML reports.
writeFileSync(join(dist, 'favicon.ico'), faviconIco(32));

let files = 0;
let bytes = 0;
(function walk(d) {
  for (const e of readdirSync(d)) {
    const p = join(d, e);
    const s = statSync(p);
    if (s.isDirectory()) walk(p);
    else { files += 1; bytes += s.size; }
  }
})(dist);
console.log(`build: ${relative(process.cwd(), dist) || dist}: ${files} files, ${(bytes / 1024).toFixed(1)} KiB`);

function faviconIco(n) {
  const px = Buffer.alloc(n * n * 4);
  const set = (x, y, [r, g, b], a = 255) => {
    if (x < 0 || y < 0 || x >= n || y >= n) return;
    const i = (y * n + x) * 4;
    px[i] = r; px[i + 1] = g; px[i + 2] = b; px[i + 3] = a;
  };
  const r = n * 0.19; // rounded corners
  for (let y = 0; y < n; y += 1) {
    for (let x = 0; x < n; x += 1) {
      const dx = Math.max(r - x - 0.5, x + 0.5 - (n - r), 0);
      const dy = Math.max(r - y - 0.5, y + 0.5 - (n - r), 0);
      if (dx * dx + dy * dy <= r * r) set(x, y, [0x1c, 0x4e, 0x80]);
    }
  }
  for (let k = 0; k <= 400; k += 1) { // one period of a sine, 3 px thick
    const x = n * (0.12 + 0.76 * (k / 400));
    const y = n * (0.5 - 0.28 * Math.sin(2 * Math.PI * (k / 400)));
    for (let oy = -1; oy <= 1; oy += 1) for (let ox = -1; ox <= 1; ox += 1) set(Math.round(x + ox * 0.7), Math.round(y + oy * 0.7), [255, 255, 255]);
  }
  const raw = Buffer.alloc((n * 4 + 1) * n);
  for (let y = 0; y < n; y += 1) px.copy(raw, y * (n * 4 + 1) + 1, y * n * 4, (y + 1) * n * 4);
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(n, 0); ihdr.writeUInt32BE(n, 4);
  ihdr[8] = 8; ihdr[9] = 6; // 8-bit RGBA
  const png = Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]),
    chunk('IHDR', ihdr), chunk('IDAT', deflateSync(raw)), chunk('IEND', Buffer.alloc(0))]);
  const head = Buffer.alloc(22);
  head.writeUInt16LE(0, 0); head.writeUInt16LE(1, 2); head.writeUInt16LE(1, 4); // ICO, 1 image
  head[6] = n; head[7] = n; head[8] = 0; head[9] = 0;
  head.writeUInt16LE(1, 10); head.writeUInt16LE(32, 12);
  head.writeUInt32LE(png.length, 14); head.writeUInt32LE(22, 18);
  return Buffer.concat([head, png]);
}

function chunk(type, data) {
  const len = Buffer.alloc(4);
  len.writeUInt32BE(data.length);
  const td = Buffer.concat([Buffer.from(type, 'ascii'), data]);
  const crc = Buffer.alloc(4);
  crc.writeUInt32BE(crc32(td));
  return Buffer.concat([len, td, crc]);
}

function crc32(buf) {
  let c = ~0;
  for (const b of buf) {
    c ^= b;
    for (let k = 0; k < 8; k += 1) c = (c >>> 1) ^ (0xedb88320 & -(c & 1));
  }
  return ~c >>> 0;
}
