// Validates glTF/GLB files with the Khronos glTF-Validator (npm package
// `gltf-validator`). Usage: node validate.mjs MODULE_DIR FILE...
// MODULE_DIR is the npm prefix holding node_modules/gltf-validator.
// Prints one summary line per file (and every error and warning); exits 1 if
// any file has an error, 2 on bad usage or an unreadable file.
import fs from 'node:fs';
import path from 'node:path';
import { createRequire } from 'node:module';

const [moduleDir, ...files] = process.argv.slice(2);
if (!moduleDir || files.length === 0) {
  console.error('usage: node validate.mjs MODULE_DIR FILE...');
  process.exit(2);
}
const require = createRequire(path.join(path.resolve(moduleDir), 'package.json'));
const validator = require('gltf-validator');

let failed = false;
for (const file of files) {
  let bytes;
  try {
    bytes = new Uint8Array(fs.readFileSync(file));
  } catch (e) {
    console.error(`${file}: cannot read: ${e.message}`);
    process.exit(2);
  }
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(data)));
      }),
  });
  const i = report.issues;
  console.log(`${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ` +
              `${i.numHints} hints (glTF-Validator ${report.validatorVersion})`);
  let printed = 0;
  for (const m of i.messages) {
    if (m.severity <= 1 && printed++ < 20) {
      const kind = m.severity === 0 ? 'error' : 'warning';
      console.log(`  ${kind} ${m.code} at ${m.pointer ?? ''}: ${m.message}`);
    }
  }
  if (i.numErrors > 0) failed = true;
}
process.exit(failed ? 1 : 0);
