/* ragrasp's 3D grasp viewer: panels of grasp scenes (hand + object), orbit / zoom, one grasp at a time
   with its type, verdict and metrics. Plain script over three's classic build (THREE, THREE.OrbitControls)
   so a page opened from disk works; the scene data is a payload object (ragrasp.viewer.assets.payload):
   {meshes: {key: {positions: base64 float32, indices: base64 uint32, color: [r, g, b, a]}},
    groups: [{title, panels: [{title, scenes: [{title, info: {label: value}, nodes: [{name, group, mesh, matrix}]}]}]}]}
   Frames render on demand (a camera move, a new grasp), never in a loop: headless and CPU-only browsers stay idle. */
(function () {
  "use strict";

  function decode(text, Type) {
    const bin = atob(text);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  function geometries(meshes) {
    const out = {};
    for (const [key, m] of Object.entries(meshes)) {
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(decode(m.positions, Float32Array), 3));
      g.setIndex(new THREE.BufferAttribute(decode(m.indices, Uint32Array), 1));
      g.computeVertexNormals();
      g.computeBoundingSphere();
      const c = m.color || [0.6, 0.6, 0.6, 1];
      // Lambert shading: a fraction of the standard material's shader, which CPU WebGL (SwiftShader) compiles slowly
      const mat = new THREE.MeshLambertMaterial({color: new THREE.Color(c[0], c[1], c[2])});
      out[key] = {geometry: g, material: mat};
    }
    return out;
  }

  function el(tag, cls, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }

  class Panel {
    constructor(parent, spec, geoms, size) {
      this.spec = spec;
      this.geoms = geoms;
      this.index = 0;
      const box = el("div", "rv-panel");
      box.appendChild(el("div", "rv-title", spec.title));
      this.canvas = el("canvas", "rv-canvas");
      this.canvas.width = size[0];
      this.canvas.height = size[1];
      box.appendChild(this.canvas);
      const nav = el("div", "rv-nav");
      this.prev = el("button", "rv-prev", "◀");
      this.next = el("button", "rv-next", "▶");
      this.count = el("span", "rv-count");
      nav.append(this.prev, this.count, this.next);
      box.appendChild(nav);
      this.caption = el("table", "rv-info");
      box.appendChild(this.caption);
      parent.appendChild(box);
      this.ctx = this.canvas.getContext("2d");
      this.renderer = sharedRenderer(size);
      this.scene = new THREE.Scene();
      this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8080a0, 0.9));
      const sun = new THREE.DirectionalLight(0xffffff, 0.8);
      sun.position.set(0.5, 0.8, 1.0);
      this.scene.add(sun);
      // the payload is in the object frame (+z up, metres): the camera's up is +z
      this.camera = new THREE.PerspectiveCamera(35, size[0] / size[1], 0.005, 10);
      this.camera.up.set(0, 0, 1);
      this.camera.position.set(0.22, -0.3, 0.18);
      this.controls = new THREE.OrbitControls(this.camera, this.canvas);
      this.controls.addEventListener("change", () => this.draw());
      this.root = new THREE.Group();
      this.scene.add(this.root);
      this.prev.onclick = () => this.show(this.index - 1);
      this.next.onclick = () => this.show(this.index + 1);
      this.show(0);
    }

    show(i) {
      const n = this.spec.scenes.length;
      this.index = ((i % n) + n) % n;
      const s = this.spec.scenes[this.index];
      this.root.clear();
      this.groups = {hand: new THREE.Group(), object: new THREE.Group()};
      for (const [name, g] of Object.entries(this.groups)) { g.name = name; this.root.add(g); }
      for (const node of s.nodes) {
        const m = this.geoms[node.mesh];
        const mesh = new THREE.Mesh(m.geometry, m.material);
        mesh.name = node.name;
        mesh.matrixAutoUpdate = false;
        mesh.matrix.fromArray(node.matrix);  // column-major 4x4, part frame -> object frame
        (this.groups[node.group] || this.root).add(mesh);
      }
      const sphere = new THREE.Box3().setFromObject(this.groups.object).getBoundingSphere(new THREE.Sphere());
      this.controls.target.copy(sphere.center);
      this.controls.update();
      this.count.textContent = ` ${this.index + 1} / ${n} `;
      const body = el("tbody");
      this.caption.replaceChildren(body);
      body.append(...Object.entries(Object.assign({grasp: s.title}, s.info)).map(([k, v]) => {
        const tr = el("tr");
        tr.append(el("th", "", k), el("td", k === "verdict" ? (String(v).startsWith("success") ? "ok" : "fail") : "", String(v)));
        return tr;
      }));
      this.draw();
    }

    setVisible(group, on) { this.groups[group].visible = on; this.draw(); }

    draw() {
      this.renderer.render(this.scene, this.camera);
      this.ctx.drawImage(this.renderer.domElement, 0, 0);
    }
  }

  // One WebGL renderer draws every panel and each panel copies the frame into its own 2D canvas: one
  // context and one shader compile per page instead of one per panel (seconds each on a CPU renderer).
  let shared = null;
  function sharedRenderer(size) {
    if (!shared) {
      shared = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
      shared.setClearColor(0xffffff, 1);
    }
    shared.setSize(size[0], size[1], false);
    return shared;
  }

  function mount(root, payload, size) {
    size = size || [420, 360];
    const panels = [];
    if (!window.THREE || !THREE.OrbitControls) {
      root.appendChild(el("p", "rv-msg", "3D viewer: three.js did not load (viewer/three.min.js)"));
      return panels;
    }
    const probe = document.createElement("canvas");
    if (!(probe.getContext("webgl2") || probe.getContext("webgl"))) {
      root.appendChild(el("p", "rv-msg", "3D viewer: this browser has no WebGL; the PNG pictures below show the same grasps"));
      return panels;
    }
    const geoms = geometries(payload.meshes);
    for (const group of payload.groups) {
      const section = el("div", "rv-group");
      if (group.title) section.appendChild(el("h3", "", group.title));
      const row = el("div", "rv-row");
      section.appendChild(row);
      root.appendChild(section);
      for (const spec of group.panels) panels.push(new Panel(row, spec, geoms, size));
    }
    return panels;
  }

  window.RagraspViewer = {mount: mount, panels: []};
  window.ragraspViewerMount = function (root, payload, size) {
    const panels = mount(root, payload, size);
    window.RagraspViewer.panels.push(...panels);
    window.ragraspViewerReady = true;
    return panels;
  };
})();
