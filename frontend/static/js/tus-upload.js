// A tus 1.0 upload of a recording as it is made: chunks are appended while the length is not
// known yet (Upload-Defer-Length: 1), sent in order, and kept until the server has counted
// them; a failed request (the network dropped, the server restarted) is retried after a pause
// from the offset the server reports (HEAD), so nothing is sent twice or lost. finish()
// declares the length with the last PATCH, and resolves once the server has stored the video.
import { ApiError, csrfHeaders } from "./api.js";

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

export class TusUpload {
  constructor(trialId, filetype) {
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
    this.done = null;
  }

  append(blob) {
    if (this.final || !blob.size) return;
    this.pending.push(blob);
    this.total += blob.size;
    this.pump();
  }

  // Declare the length and wait until every byte is counted and the video stored.
  finish() {
    this.final = true;
    this.pump();
    return this.sending;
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
  }

  // Learn how much the server counted and drop what it has from the pending blobs.
  async head() {
    const response = await fetch(this.location, { method: "HEAD", credentials: "same-origin", headers: { ...TUS } });
    if (!response.ok) throw new ApiError(response.status, null);
    this.acknowledge(Number(response.headers.get("Upload-Offset")));
  }

  acknowledge(offset) {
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
