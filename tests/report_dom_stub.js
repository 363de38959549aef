// Minimal DOM stand-in: enough to run the report page's script and drive its handlers.
const fs = require('fs');
const page = fs.readFileSync(process.argv[2], 'utf8');
const script = [...page.matchAll(/<script>([\s\S]*?)<\/script>/g)].pop()[1];
function El(tag, attrs) {
  this.tag = tag; this.attrs = Object.assign({}, attrs); this.dataset = {}; this.style = {}; this.handlers = {};
  for (const [k, v] of Object.entries(this.attrs)) if (k.startsWith('data-'))
    this.dataset[k.slice(5).replace(/-([a-z])/g, (m, c) => c.toUpperCase())] = v;
  this.classList = { add() {}, remove() {} };
}
El.prototype.setAttribute = function (k, v) { this.attrs[k] = String(v); };
El.prototype.getAttribute = function (k) { return this.attrs[k] === undefined ? null : this.attrs[k]; };
El.prototype.addEventListener = function (t, f) { this.handlers[t] = f; };
El.prototype.getBoundingClientRect = function () { return { left: 0, top: 0, width: 900, height: 620 }; };
El.prototype.closest = function () { return this; };
const elems = [];
for (const m of page.matchAll(/<(path|polyline|circle|rect|input|svg|div|button)\b([^>]*)>/g)) {
  const attrs = {};
  for (const a of m[2].matchAll(/([\w-]+)="([^"]*)"/g)) attrs[a[1]] = a[2];
  if (m[2].includes(' checked')) attrs.checked = true;
  const e = new El(m[1], attrs); e.value = attrs.value; e.checked = !!attrs.checked; elems.push(e);
}
const byId = id => elems.find(e => e.attrs.id === id);
const svgEls = elems.filter(e => ['path', 'polyline', 'circle', 'rect'].includes(e.tag));
const svg = byId('map'); svg.clientWidth = 900;
svg.querySelectorAll = sel => {
  if (sel === '[class]') return svgEls.filter(e => e.attrs.class);
  if (sel === '[data-sw]') return svgEls.filter(e => 'data-sw' in e.attrs);
  if (sel === '[data-da]') return svgEls.filter(e => 'data-da' in e.attrs);
  const [tag, cls] = sel.split('.');
  return svgEls.filter(e => e.tag === tag && (e.attrs.class || '').split(' ').includes(cls));
};
const winHandlers = {};
global.window = { addEventListener: (t, f) => { winHandlers[t] = f; } };
global.document = {
  getElementById: byId,
  querySelectorAll: sel => sel === '#controls input' ? elems.filter(e => e.tag === 'input') : [],
};
eval(script);
const vb0 = svg.getAttribute('viewBox');
svg.handlers.wheel({ preventDefault() {}, deltaY: -100, clientX: 450, clientY: 310 });
const vb1 = svg.getAttribute('viewBox');
svg.handlers.mousedown({ clientX: 100, clientY: 100 });
winHandlers.mousemove({ clientX: 150, clientY: 120, target: svg });
winHandlers.mouseup();
const vb2 = svg.getAttribute('viewBox');
const readout = byId('readout').textContent;
const box = elems.find(e => e.tag === 'input' && e.value.startsWith('V-'));
box.checked = false; box.handlers.change();
const hidden = svgEls.filter(e => e.style.display === 'none').length;
svg.handlers.dblclick();
const wp = svg.querySelectorAll('circle.wpt')[0];
console.log(JSON.stringify({ vb0, vb1, vb2, vb3: svg.getAttribute('viewBox'), readout, hidden,
  hidden_vehicle: box.value, wp_r: wp ? wp.getAttribute('r') : null,
  sw: svgEls.find(e => 'data-sw' in e.attrs).getAttribute('stroke-width') }));
