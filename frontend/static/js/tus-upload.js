// A tus 1.0 upload of a recording as it is made: chunks are appended while the length is not
// known yet (Upload-Defer-Length: 1), sent in order, and kept until the server has counted
// them; a failed request (the network dropped, the server restarted) is retried after a pause
// from the offset the server reports (HEAD), so nothing is sent twice or lost. finish()
// declares the length with the last PATCH, and resolves once the server has stored the video.
// Every chunk is also kept in IndexedDB until counted, so after a reload `resumeUploads()`
// sends what the page had not sent yet and ends the upload (the recording ended with the page).
import { api, ApiError, csrfHeaders } from "./api.js";

const UPLOADS = "/api/v1/uploads";
const TUS = { "Tus-Resumable": "1.0.0" };
const RETRY_MS = [500, 1000, 2000, 4000];

function metadata(pairs) {
  return Object.entries(pairs)
    .filter(([, value]) => value !== null && value !== undefined)
    .map(([key, value]) => `${key} ${btoa(String(value))}`)
    .join(",");
}

async function failure(response) {
  const body = await response.json().catch(() => null);
  return new ApiError(response.status, body);
}

// -- IndexedDB: each upload's record and its chunks not yet counted ------------------------------

const DB = "forceskill-uploads";

function request(req) {
  return new Promise((resolve, reject) => {
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error);
  });
}

let opened = null;
function database() {
  if (!opened) {
    const req = indexedDB.open(DB, 1);
    req.onupgradeneeded = () => {
      req.result.createObjectStore("uploads", { keyPath: "id" });
      req.result.createObjectStore("chunks", { keyPath: ["id", "start"] });
    };
    opened = request(req);
  }
  return opened;
}

async function store(name, mode = "readonly") {
  return (await database()).transaction(name, mode).objectStore(name);
}

const kept = {
  async put(name, value) {
    await request((await store(name, "readwrite")).put(value));
  },
  async remove(name, key) {
    await request((await store(name, "readwrite")).delete(key));
  },
  async all(name, range) {
    return request((await store(name)).getAll(range));
  },
  chunksOf(id) {
    return IDBKeyRange.bound([id, 0], [id, Number.MAX_SAFE_INTEGER]);
  },
};

export class TusUpload {
  constructor(trialId, filetype, id = crypto.randomUUID()) {
    this.id = id;
    this.trialId = trialId;
    this.filetype = filetype;
    this.location = null;
    this.offset = 0; // bytes the server has counted
    this.pending = []; // blobs not yet counted, in order; the first starts at `offset`
    this.total = 0; // bytes appended so far
    this.final = false;
    this.failed = null; // an error the server gave for good (403, 413, 422...)
    this.retries = 0; // requests retried after a failure (read by the browser tests)
    this.sending = null;
    this.sync = null; // { offset_s, sync_error_s } to store once the video is (kept with it)
    this.saving = Promise.resolve(); // the IndexedDB writes, in order
  }

  // Keep (in order) what a reload needs to finish this upload: its record, a chunk.
  keep(write) {
    this.saving = this.saving.then(write).catch(() => null); // no IndexedDB: memory only
    return this.saving;
  }

  record() {
    const { id, trialId, filetype, location, total, sync } = this;
    return kept.put("uploads", { id, trialId, filetype, location, total, sync });
  }

  append(blob) {
    if (this.final || !blob.size) return;
    const start = this.total;
    this.pending.push(blob);
    this.total += blob.size;
    this.keep(() => kept.put("chunks", { id: this.id, start, blob })).then(() => this.keep(() => this.record()));
    this.pump();
  }

  keepSync(sync) {
    this.sync = sync;
    this.keep(() => this.record());
  }

  // Declare the length and wait until every byte is counted and the video stored.
  async finish() {
    this.final = true;
    await this.pump();
    if (this.sync) await api(`/media/trials/${this.trialId}/sync`, { method: "PUT", body: this.sync });
    await this.forget();
  }

  async forget() {
    await this.saving;
    const chunks = await kept.all("chunks", kept.chunksOf(this.id)).catch(() => []);
    for (const chunk of chunks) await kept.remove("chunks", [this.id, chunk.start]).catch(() => null);
    await kept.remove("uploads", this.id).catch(() => null);
  }

  pump() {
    if (!this.sending) this.sending = this.run().finally(() => { this.sending = null; });
    return this.sending;
  }

  async run() {
    while (!this.failed) {
      const last = this.final && this.offset + this.bytesPending() === this.total;
      if (!this.pending.length && !last) return;
      try {
        if (!this.location) await this.create();
        await this.send(last);
        this.retries = 0;
        if (last && !this.pending.length) return;
      } catch (error) {
        if (error instanceof ApiError && error.status !== 409 && error.status < 500) {
          this.failed = error;
          throw error;
        }
        this.retries += 1;
        await new Promise((resolve) => setTimeout(resolve, RETRY_MS[Math.min(this.retries, RETRY_MS.length) - 1]));
        if (this.location) await this.head().catch(() => null);
      }
    }
    throw this.failed;
  }

  bytesPending() {
    return this.pending.reduce((sum, blob) => sum + blob.size, 0);
  }

  async create() {
    const response = await fetch(UPLOADS, {
      method: "POST",
      credentials: "same-origin",
      headers: {
        ...TUS, ...csrfHeaders(), "Upload-Defer-Length": "1",
        "Upload-Metadata": metadata({ trial_id: this.trialId, filetype: this.filetype }),
      },
    });
    if (response.status !== 201) throw await failure(response);
    this.location = response.headers.get("Location");
    this.keep(() => this.record());
  }

  // Learn how much the server counted and drop what it has from the pending blobs.
  async head() {
    const response = await fetch(this.location, { method: "HEAD", credentials: "same-origin", headers: { ...TUS } });
    if (!response.ok) throw new ApiError(response.status, null);
    this.acknowledge(Number(response.headers.get("Upload-Offset")));
  }

  acknowledge(offset) {
    const counted = this.offset;
    this.keep(async () => {
      for (const chunk of await kept.all("chunks", kept.chunksOf(this.id))) {
        if (chunk.start >= counted && chunk.start + chunk.blob.size <= offset) await kept.remove("chunks", [this.id, chunk.start]);
      }
    });
    let skip = offset - this.offset;
    while (skip > 0 && this.pending.length) {
      const first = this.pending[0];
      if (first.size <= skip) {
        skip -= first.size;
        this.pending.shift();
      } else {
        this.pending[0] = first.slice(skip);
        skip = 0;
      }
    }
    this.offset = offset;
  }

  async send(last) {
    const body = new Blob(this.pending);
    const headers = {
      ...TUS, ...csrfHeaders(), "Upload-Offset": String(this.offset),
      "Content-Type": "application/offset+octet-stream",
    };
    if (last) headers["Upload-Length"] = String(this.total);
    const response = await fetch(this.location, { method: "PATCH", credentials: "same-origin", headers, body });
    if (response.status !== 204) throw await failure(response);
    this.acknowledge(Number(response.headers.get("Upload-Offset")));
  }
}

// After a reload: finish every upload a page of this browser left unfinished, from what the
// server counted (HEAD) and the chunks kept here; the number finished.
export async function resumeUploads() {
  const records = await kept.all("uploads").catch(() => []);
  let finished = 0;
  for (const record of records) {
    const upload = new TusUpload(record.trialId, record.filetype, record.id);
    Object.assign(upload, { location: record.location, sync: record.sync });
    const chunks = await kept.all("chunks", kept.chunksOf(record.id));
    try {
      if (upload.location) await upload.head();
      const from = upload.offset;
      upload.pending = chunks.filter((c) => c.start + c.blob.size > from)
        .map((c) => (c.start < from ? c.blob.slice(from - c.start) : c.blob));
      upload.total = from + upload.bytesPending(); // what was kept: the recording ended there
      await upload.finish();
      finished += 1;
    } catch (error) {
      if (error instanceof ApiError && error.status === 404) await upload.forget(); // expired or withdrawn
    }
  }
  return finished;
}
