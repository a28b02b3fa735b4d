// Validate glTF files with the Khronos glTF-Validator (npm package gltf-validator, installed by
// `npm ci --prefix <repository>`): prints one JSON report summary per file, exits 1 on errors.
const fs = require("fs");
const path = require("path");
const validator = require(path.join(__dirname, "..", "node_modules", "gltf-validator"));

async function main(files) {
  let failed = false;
  for (const file of files) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)));
    const issues = report.issues;
    console.log(JSON.stringify({
      file, numErrors: issues.numErrors, numWarnings: issues.numWarnings,
      numInfos: issues.numInfos, messages: issues.messages.slice(0, 20),
    }));
    failed = failed || issues.numErrors > 0;
  }
  process.exit(failed ? 1 : 0);
}

main(process.argv.slice(2)).catch((e) => { console.error(String(e)); process.exit(2); });
